# Version note: version 0.1's screening; its "auto" is today's disc_lr_factor="per_sample" (see docs/defaults.md).
# Version 0.1's defaults by evidence (2 of 2): PPODICE candidates vs PPO on Hopper-v5 with the paper's shared recipe.
# 4 algorithms x 3 seeds x 300k steps. Results: benchmarks/results/defaults_hopper, read in docs/defaults.md.
#   sb3-ppodice sweep run sweeps/defaults_hopper.yml --out benchmarks/results/defaults_hopper --workers 2
# PPO part: hyperparams/paper/{ppo,ppodice}.yml (the same PPO recipe for both). On this recipe our defaults
# (disc_lr_factor auto = 10 up to the last bit, ReLU) are the paper's stated values, so ppodice_paper stands for them;
# ppodice is the remedy tried first (auto c with LeakyReLU units), ppodice_authors the authors' code as it ran.
name: defaults_hopper
description: PPODICE defaults by evidence, Hopper-v5, paper recipe, 3 seeds
n_timesteps: 300000
envs: [Hopper-v5]
seeds: [0, 1, 2]
evaluation: {freq: 10000, n_episodes: 5, deterministic: true}
diagnostics: true
algorithms:
  ppo: {hyperparams_file: ../hyperparams/paper/ppo.yml}
  ppodice:
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: {disc_lr_factor: auto, disc_activation_fn: torch.nn.LeakyReLU}
  ppodice_paper:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
  ppodice_authors:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: {n_disc_steps: 1, disc_lr_factor: 1.0, disc_lr_schedule: constant}
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
