# Where PPO breaks: Hopper-v5 with the paper's shared recipe at learning rates 1e-3 and 3e-3 (3.3x and 10x the
# recipe's 3e-4, still linearly decayed to 0), seeds 0-4, 1M steps. The 3e-4 runs are in benchmarks/results/mujoco_v5.
# The PPO runs do not depend on PPODICE's defaults, so they ran first; PPODICE at version 0.2's defaults (pinned
# here, as in sweeps/mujoco_v5_02.yml) joined the spec afterwards (finished runs are kept by their config hash, so
# adding an algorithm reruns nothing). ppodice_target002 is the same with target_divergence 0.02: on this recipe the
# divergence after a PPO update is about 0.01-0.04 even at lr 3e-3 (benchmarks/regularizer_probe.py, first 10
# updates), so the default target 0.1 keeps lambda at its floor; 0.02 lets the penalty bind, which is what the
# stability claim needs to be tested at all. ppodice_chain is the 0.2 defaults with divergence_estimator: chain (the
# chain rule's estimate: the policy's own KL per state in closed form plus a state-only discriminator), whose estimate
# follows the policy's step by construction, so that the target 0.1 binds when an update moves the policy further.
# Its state part is small (docs/defaults.md, "The chain rule"), so this arm is in effect PPO with an adaptive per-state
# KL penalty on top of the clip, plus a small state term.
#   sb3-ppodice sweep run sweeps/hopper_lr.yml --out benchmarks/results/hopper_lr --workers 1 --order seed
name: hopper_lr
description: PPO (and PPODICE) on Hopper-v5 at learning rates where PPO breaks, paper recipe, 5 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [Hopper-v5]
seeds: [0, 1, 2, 3, 4]
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
# a run stopped mid-way (a session ends) resumes from its last checkpoint; not part of the run ids
checkpoint_freq: 100000
algorithms:
  ppo:
    hyperparams_file: ../hyperparams/paper/ppo.yml
    grid:
      learning_rate: [lin_1.0e-3, lin_3.0e-3]
  ppodice:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
    grid:
      learning_rate: [lin_1.0e-3, lin_3.0e-3]
  ppodice_target002:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      dice_lambda: target
      target_divergence: 0.02
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
    grid:
      learning_rate: [lin_1.0e-3, lin_3.0e-3]
  ppodice_chain:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
      divergence_estimator: chain
    grid:
      learning_rate: [lin_1.0e-3, lin_3.0e-3]
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
