# The published comparison again: PPODICE at version 0.2's defaults on sweeps/mujoco_v5.yml's envs, seeds
# and protocol (paper recipe, 5 seeds, 1M steps), 10 runs. They stand beside that sweep's committed PPO, version 0.1
# defaults and authors' runs of the same seeds (benchmarks/results/mujoco_v5; devtools/docs/results.py reads both
# folders). The defaults: dice_lambda target (0.1), K 1, disc_lr_factor auto (0.15 Adam movement per update),
# recycling of dormant discriminator units (0.025); they are pinned here, so the runs mean the same if defaults move.
# ppodice_chain (added 2026-12-24) is the same with divergence_estimator: chain, the candidate estimator, not made
# the default (docs/defaults.md, "The chain rule at 1M"); adding it reran nothing.
#   sb3-ppodice sweep run sweeps/mujoco_v5_02.yml --out benchmarks/results/mujoco_v5_02 --workers 1 --order seed
name: mujoco_v5_02
description: PPODICE 0.2 defaults on MuJoCo v5, paper recipe, 5 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [Hopper-v5, HalfCheetah-v5]
seeds: [0, 1, 2, 3, 4]
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
# a run stopped mid-way (a session ends) resumes from its last checkpoint; not part of the run ids
checkpoint_freq: 100000
algorithms:
  ppodice:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: &defaults_02
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
  ppodice_chain:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      <<: *defaults_02
      divergence_estimator: chain
bootstrap: {n_resamples: 2000, seed: 0}
