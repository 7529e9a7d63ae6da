# The cliff of overcommitment with and without PPODICE's regulariser, on the batched engine.
# PPO (the study's settings: 50 whole episodes per iteration, 10 epochs of minibatches of 64, clip 0.2, GAE lambda = 1,
# gamma = 1) and PPODICE (the same PPO, plus the regulariser at its defaults: target lambda 0.1, K = 1, the Adam step
# budget, recycling; the divergence discounted by 0.99) on softmax x linear (linear discriminator on the tiles) /
# 2 x 32 ReLU (2 x 32 discriminator on the position) x SGD / Adam. Both algorithms get the same 275 step sizes and
# seeds, drawn log-uniformly in [1e-6, 1e2] (at least 26 per decade), and a 200-iteration cap.
#   sb3-ppodice sweep run sweeps/cliff_ppodice.yml --dry-run
#   sb3-ppodice sweep run sweeps/cliff_ppodice.yml --out benchmarks/results/cliff_ppodice --workers 1
# PPO's panels do not depend on PPODICE's defaults, so they can run first (a later whole run keeps them):
#   sb3-ppodice sweep run sweeps/cliff_ppodice.yml --out benchmarks/results/cliff_ppodice --workers 1 --only ppo
name: cliff_ppodice
kind: stepsize_batched
description: PPO and PPODICE, softmax x linear / MLP x SGD / Adam, 275 log-uniform step sizes in [1e-6, 1e2], 200 iterations
study:
  algorithms: [ppo, ppodice]
  policies: [softmax]
  approximators: [linear, mlp]
  optimizers: [sgd, adam]
  step_sizes: {low: 1.0e-6, high: 1.0e+2, n: 275}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 200
  dice: {gamma: 0.99, dice_lambda: target, target_divergence: 0.1, n_disc_steps: 1, recycle_threshold: 0.025}
