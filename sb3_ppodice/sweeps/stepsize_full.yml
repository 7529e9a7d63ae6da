# The step-size study at full size: REINFORCE, PPO and PPODICE x SGD / RMSprop / Adam x softmax
# (TwoGoalDiscrete) / squashed Gaussian (TwoGoal) x 20 step sizes drawn log-uniformly in [1e-5, 1] x 10 seeds
# = 3600 runs, each until the return lower bound reaches the threshold or 500 iterations / 1M steps.
# Thousands of core-hours at worst (every run at its cap): check the plan, then run it on a cluster:
#   sb3-ppodice sweep run sweeps/stepsize_full.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_full.yml --executor ray --address auto
# One common step-size range for all optimisers (paired draws); SGD's useful range lies higher than Adam's.
name: stepsize_full
kind: stepsize_study
description: REINFORCE / PPO / PPODICE x SGD / RMSprop / Adam x softmax / squashed Gaussian, 20 step sizes, 10 seeds
n_timesteps: 1000000      # timestep cap
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
evaluation:
  freq: 50000
  n_episodes: 10
  deterministic: true
study:
  step_sizes: {low: 1.0e-5, high: 1.0, n: 20}
  seed: 0
  optimizers: [sgd, rmsprop, adam]
  parameterisations: [softmax, squashed_gaussian]
  threshold: 5.0
  n_episodes: 20
  max_iterations: 500
algorithms:
  reinforce:
    hyperparams:
      n_episodes: 10        # episodes per update (whole-episode returns, gamma = 1)
      use_baseline: false
  ppo:
    hyperparams: &ppo
      n_steps: 512
      batch_size: 64
      n_epochs: 4
      gamma: 0.99
      gae_lambda: 0.95
      ent_coef: 0.0
  ppodice:
    hyperparams: *ppo
bootstrap:
  n_resamples: 1000
  seed: 0
