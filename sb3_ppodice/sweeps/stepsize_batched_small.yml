# Try the batched step-size engine first (a few minutes on 2 cores): REINFORCE with a linear softmax policy on the
# tile coding, SGD and Adam, 100 step sizes drawn log-uniformly in [1e-6, 1e+2], 50 episodes per iteration, stop at
# mean - 3 sd / sqrt(50) >= 5 or 100 iterations. The full grid is sweeps/stepsize_seed.yml.
#   sb3-ppodice sweep run sweeps/stepsize_batched_small.yml --workers 2
name: stepsize_batched_small
kind: stepsize_batched
description: REINFORCE, linear softmax, SGD / Adam, 100 log-uniform step sizes in [1e-6, 1e+2], 100 iterations
study:
  algorithms: [reinforce]
  policies: [softmax]
  approximators: [linear]
  optimizers: [sgd, adam]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 100}
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
