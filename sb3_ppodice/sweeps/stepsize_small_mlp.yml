# The small PPO check (sweeps/stepsize_ppo_small.yml against sweeps/stepsize_batched_small.yml) on the 2 x 32 ReLU
# network instead of the tile coding (the study's "softmax-linear and softmax-NN panels"): REINFORCE and PPO
# with the same 100 step sizes, agent seeds and 100-iteration cap, softmax over the 9 moves, SGD and Adam. PPO's
# update is SB3's on 50 whole episodes per iteration (10 epochs of minibatches of 64, clip 0.2, GAE lambda 1,
# gamma 1, value loss 0.5, gradient norm 0.5).
#   sb3-ppodice sweep run sweeps/stepsize_small_mlp.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_small_mlp.yml --out benchmarks/results/stepsize_small_mlp --workers 2
name: stepsize_small_mlp
kind: stepsize_batched
description: REINFORCE and PPO, softmax on a 2 x 32 ReLU network, SGD / Adam, 100 log-uniform step sizes in [1e-6, 1e+2], 100 iterations
study:
  algorithms: [reinforce, ppo]
  policies: [softmax]
  approximators: [mlp]
  optimizers: [sgd, adam]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 100}
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
