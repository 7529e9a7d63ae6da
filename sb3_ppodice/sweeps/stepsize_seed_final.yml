# The step-size study's final-return protocol (its Figure 2, bottom row): no early stop, every agent runs
# all 2,000 iterations, and its final return is the mean return of its last 300 episodes (6 iterations of 50). The
# softmax panels of sweeps/stepsize_seed.yml (linear and network, SGD / the study's RMSprop, beta 0.05 / Adam) with
# its 800 step sizes and seeds. Success and iterations are those of the first success: the early-stopping run's.
# Without early stops every agent that never freezes costs 2,000 iterations, hence the longer estimate:
#   sb3-ppodice sweep run sweeps/stepsize_seed_final.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_seed_final.yml --out benchmarks/results/stepsize_seed_final --workers 2
name: stepsize_seed_final
kind: stepsize_batched
description: REINFORCE softmax x linear / MLP x SGD / RMSprop / Adam, 800 step sizes, 2,000 iterations, no early stop
study:
  algorithms: [reinforce]
  policies: [softmax]
  approximators: [linear, mlp]
  optimizers: [sgd, rmsprop, adam]
  step_sizes: {low: 1.0e-8, high: 1.0e+4, n: 800}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 2000
  baseline: false
  rmsprop_beta: 0.05
  final_return: true
  final_episodes: 300
