# The step-size study's RMSprop: v <- v + beta (g^2 - v) with the study's beta = 0.05 (torch's alpha 0.95),
# v from 0 and no bias correction, so the first step is 1 / sqrt(0.05), about 4.5 step sizes. The four RMSprop panels
# of sweeps/stepsize_seed.yml (policies x approximators), with its 800 step sizes, seeds, stopping rule and cap; that
# sweep's RMSprop panels (torch's decay 0.99, beta 0.01) stay as the ablation.
#   sb3-ppodice sweep run sweeps/stepsize_seed_rmsprop.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_seed_rmsprop.yml --out benchmarks/results/stepsize_seed_rmsprop --workers 2
name: stepsize_seed_rmsprop
kind: stepsize_batched
description: REINFORCE with the study's RMSprop (beta 0.05), 2 policies x 2 approximators, 800 step sizes in [1e-8, 1e4]
study:
  algorithms: [reinforce]
  policies: [softmax, squashed_gaussian]
  approximators: [linear, mlp]
  optimizers: [rmsprop]
  step_sizes: {low: 1.0e-8, high: 1.0e+4, n: 800}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 2000
  baseline: false
  rmsprop_beta: 0.05
