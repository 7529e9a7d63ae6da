# Version note: version 0.1's screening; its "auto" is today's disc_lr_factor="per_sample" (see docs/defaults.md).
# Its entries leave the keys that later versions added (recycling, lambda target, the estimator) to the zoo file, so
# a rerun today plans runs of other ids than the committed ones: the committed folders are the record.
# Version 0.1's defaults by evidence (1 of 2): PPODICE candidates vs PPO on CartPole-v1 with the zoo's settings.
# 6 algorithms x 5 seeds x 100k steps. Results: benchmarks/results/defaults_cartpole, read in docs/defaults.md.
#   sb3-ppodice sweep run sweeps/defaults_cartpole.yml --out benchmarks/results/defaults_cartpole --workers 2
# PPO part: the selected CartPole-v1 entry of hyperparams/ppo.yml / ppodice.yml (the zoo's tuned PPO values).
# Every candidate pins its PPO-DICE values, so the runs mean the same whatever the defaults are:
#   ppodice_relu_auto  our defaults (K 5, disc_lr_factor auto = 1.5 here, ReLU)
#   ppodice_paper      the paper's stated values (K 5, c 10)
#   ppodice_authors    the authors' code as it ran (K 1, c 1, constant discriminator learning rate)
#   ppodice            the remedy tried first (auto c with LeakyReLU units)
#   ppodice_leaky_c10  LeakyReLU alone (ablation)
name: defaults_cartpole
description: PPODICE defaults by evidence, CartPole-v1, zoo settings, 5 seeds
n_timesteps: 100000
envs: [CartPole-v1]
seeds: [0, 1, 2, 3, 4]
evaluation: {freq: 10000, n_episodes: 5, deterministic: true}
diagnostics: true
algorithms:
  ppo: {}
  ppodice:
    hyperparams: {disc_lr_factor: auto, disc_activation_fn: torch.nn.LeakyReLU}
  ppodice_paper:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: {n_disc_steps: 5, disc_lr_factor: 10.0, disc_lr_schedule: follow, disc_activation_fn: torch.nn.ReLU}
  ppodice_authors:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: {n_disc_steps: 1, disc_lr_factor: 1.0, disc_lr_schedule: constant, disc_activation_fn: torch.nn.ReLU}
  ppodice_leaky_c10:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: {disc_lr_factor: 10.0, disc_activation_fn: torch.nn.LeakyReLU}
  ppodice_relu_auto:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: {disc_lr_factor: auto, disc_activation_fn: torch.nn.ReLU}
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
