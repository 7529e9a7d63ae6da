# The step-size study at its original scale on the batched engine: REINFORCE (50 episodes per iteration,
# gamma = 1, no baseline) x softmax / squashed Gaussian x linear on 16 tilings x 4 tiles per dimension / 2 x 32 ReLU
# network x SGD / RMSprop / Adam = 12 panels, each with the same 800 step sizes drawn log-uniformly in [1e-8, 1e4].
# An agent stops when mean - 3 sd / sqrt(50) of an iteration's returns reaches 5 (only a policy that mostly reaches
# the far +10 goal does), or at 2,000 iterations. Panels are committed as they finish; a running panel saves a
# checkpoint every 5 min, and a stopped sweep resumes each unfinished panel from its last one (same results):
#   sb3-ppodice sweep run sweeps/stepsize_seed.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_seed.yml --out benchmarks/results/stepsize_seed --workers 2
# RMSprop here is torch's default decay 0.99 (rmsprop_beta 0.01, a first step of 10 step sizes), pinned: these panels
# ran before the study's own rate existed in the engine, and are kept as an ablation. The study's RMSprop
# (beta 0.05) is sweeps/stepsize_seed_rmsprop.yml.
name: stepsize_seed
kind: stepsize_batched
description: REINFORCE, 2 policies x 2 approximators x 3 optimizers, 800 log-uniform step sizes in [1e-8, 1e4]
study:
  algorithms: [reinforce]
  policies: [softmax, squashed_gaussian]
  approximators: [linear, mlp]
  optimizers: [sgd, rmsprop, adam]
  step_sizes: {low: 1.0e-8, high: 1.0e+4, n: 800}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 2000
  baseline: false
  rmsprop_beta: 0.01
