# The PPO check at the small spec's scale, for a first answer to "does the cliff appear for PPO too?": the same 100
# step sizes, agent seeds and 100-iteration cap as sweeps/stepsize_batched_small.yml (REINFORCE), with PPO's update
# as SB3 implements it on 50 whole episodes per iteration (10 epochs of minibatches of 64, clip 0.2, GAE lambda 1,
# gamma 1, value loss 0.5, gradient norm 0.5), linear softmax on the tile coding, SGD and Adam. The dry run's bound
# is 42 min per panel on one core (PPO costs about 50x REINFORCE per step); the full PPO check is
# sweeps/stepsize_ppo.yml.
#   sb3-ppodice sweep run sweeps/stepsize_ppo_small.yml --out benchmarks/results/stepsize_ppo_small --workers 2
name: stepsize_ppo_small
kind: stepsize_batched
description: PPO, linear softmax, SGD / Adam, 100 log-uniform step sizes in [1e-6, 1e+2], 100 iterations
study:
  algorithms: [ppo]
  policies: [softmax]
  approximators: [linear]
  optimizers: [sgd, adam]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 100}
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
