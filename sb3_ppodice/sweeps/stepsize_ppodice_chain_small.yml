# PPODICE with the chain-rule estimate (divergence_estimator: chain) on the agents of sweeps/stepsize_ppo_small.yml:
# the same 100 step sizes and seeds, the study's PPO settings, softmax x linear (a linear state-only discriminator on
# the tiles) x Adam / SGD, 100 iterations. Its own folder: its panels have the names of stepsize_ppodice_small's joint
# ones. devtools.docs.stepsize_ppo pairs them with the PPO panels of benchmarks/results/stepsize_ppo_small.
#   sb3-ppodice sweep run sweeps/stepsize_ppodice_chain_small.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_ppodice_chain_small.yml --out benchmarks/results/stepsize_ppodice_chain_small --workers 1
name: stepsize_ppodice_chain_small
kind: stepsize_batched
description: PPODICE (chain rule), linear softmax, Adam / SGD, 100 log-uniform step sizes in [1e-6, 1e+2], 100 iterations
study:
  algorithms: [ppodice]
  policies: [softmax]
  approximators: [linear]
  optimizers: [adam, sgd]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 100}
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
  dice: {divergence_estimator: chain}
