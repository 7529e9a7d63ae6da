# The step-size study, small: PPO vs PPODICE with Adam on TwoGoalDiscrete (softmax policy), 8 step sizes drawn
# log-uniformly in [1e-5, 1e-1] from seed 0, 3 seeds = 48 runs. Does PPODICE's regulariser move the "cliff of
# overcommitment" (entropy collapse onto the near +1 goal above the best step size)?
#   sb3-ppodice sweep run sweeps/stepsize_small.yml --workers 2
# Each run stops when mean - 3 sd / sqrt(20) of its last 20 training returns >= 5 (only a policy that mostly
# reaches the far +10 goal gets there), else after 100 iterations (51,200 steps). Sized to finish in about
# 30 minutes on 2 cores with 2 workers (see docs/experiments.md for the timing runs).
name: stepsize_small
kind: stepsize_study
description: PPO vs PPODICE, Adam, softmax on TwoGoalDiscrete, 8 log-uniform step sizes, 3 seeds
n_timesteps: 51200        # timestep cap (= 100 iterations of 512 steps)
seeds: [0, 1, 2]
evaluation:
  freq: 10240
  n_episodes: 5
  deterministic: true
study:
  step_sizes: {low: 1.0e-5, high: 1.0e-1, n: 8}
  seed: 0                  # the step-size draws
  optimizers: [adam]
  parameterisations: [softmax]
  threshold: 5.0
  n_episodes: 20
  max_iterations: 100
algorithms:
  ppo:
    hyperparams: &ppo
      n_steps: 512
      batch_size: 64
      n_epochs: 4
      gamma: 0.99
      gae_lambda: 0.95
      ent_coef: 0.0
  ppodice:
    hyperparams: *ppo      # PPO's settings + the shipped PPODICE defaults (hyperparams/ppodice.yml `default`)
bootstrap:
  n_resamples: 1000
  seed: 0
