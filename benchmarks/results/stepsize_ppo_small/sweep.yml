# PPODICE beside PPO on the agents of sweeps/stepsize_ppo_small.yml: the same 100 step sizes and seeds, the study's
# PPO settings, softmax x linear (a linear discriminator on the tiles) x Adam / SGD, 100 iterations. The PPO panels
# have the hashes of stepsize_ppo_small's, so in its folder only the PPODICE panels run: a small-scale first look at
# whether the regulariser moves the cliff, before sweeps/cliff_ppodice.yml (275 agents, 200 iterations, both
# approximators).
#   sb3-ppodice sweep run sweeps/stepsize_ppodice_small.yml --out benchmarks/results/stepsize_ppo_small --workers 1
name: stepsize_ppodice_small
kind: stepsize_batched
description: PPO and PPODICE, linear softmax, Adam / SGD, 100 log-uniform step sizes in [1e-6, 1e+2], 100 iterations
study:
  algorithms: [ppo, ppodice]
  policies: [softmax]
  approximators: [linear]
  optimizers: [adam, sgd]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 100}
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
