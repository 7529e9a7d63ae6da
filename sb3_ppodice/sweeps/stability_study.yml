# The convergence / stability study: 2 envs x 3 algorithms x 3 learning rates x 2 batch sizes x 5 seeds
# = 180 runs of 1M steps. Hundreds of core-hours (TD3 runs at under 100 steps/s on one core): run it on a
# cluster through Ray (docs/experiments.md), and check the plan first:
#   sb3-ppodice sweep run sweeps/stability_study.yml --dry-run
#   sb3-ppodice sweep run sweeps/stability_study.yml --executor ray --address auto
# Hyperparameters: the selected -v5 entry of the shipped hyperparams/<algo>.yml (the zoo's v4 settings
# translated to v5), with learning_rate and batch_size swept. batch_size means the SGD minibatch for PPO and
# PPODICE (it must divide n_steps * n_envs = 512) and the replay sample per gradient step for TD3.
name: stability_study
description: PPODICE vs PPO vs TD3 on HalfCheetah-v5 and Hopper-v5, learning rate x batch size, 5 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [HalfCheetah-v5, Hopper-v5]
seeds: [0, 1, 2, 3, 4]
evaluation:
  freq: 25000
  n_episodes: 10
  deterministic: true
diagnostics: true
algorithms:
  ppo:
    grid:
      learning_rate: [1.0e-4, 3.0e-4, 1.0e-3]
      batch_size: [64, 256]
  ppodice:
    grid:
      learning_rate: [1.0e-4, 3.0e-4, 1.0e-3]
      batch_size: [64, 256]
  td3:
    grid:
      learning_rate: [1.0e-4, 3.0e-4, 1.0e-3]
      batch_size: [100, 256]
thresholds:            # common per-env levels for time-to-threshold (censored when never reached)
  HalfCheetah-v5: 3000.0
  Hopper-v5: 2000.0
comparisons:
  baseline: ppodice    # pre-declared family: each algorithm's best configuration vs PPODICE's, per env
  metric: final_eval_return
bootstrap:
  n_resamples: 5000
  seed: 0
