# The step-size study's Figure 5 (its Section 7): PPO's final entropy against step size with entropy coefficient 0
# (SB3's entropy loss, ent_coef * -mean(entropy) per minibatch; the exact entropy of each softmax), beside REINFORCE.
# One spec per coefficient (0, 0.01, 0.1: stepsize_ppo_entropy.yml, _001.yml, _01.yml; the study's own coefficients
# are not in our copy of it), each with its own output folder, since a panel's folder is named by algorithm, policy,
# approximator and optimizer only. REINFORCE's two panels (the same step sizes, seeds and cap) are in this spec only:
# the coefficient is PPO's, so they would be the same in the other two.
# Softmax x linear / 2 x 32 ReLU x Adam, 500 step sizes log-uniform in [1e-8, 1e4], no early stop (final_return: every
# agent runs the whole cap; final entropy and the mean return of the last 300 episodes). The cap is 100 iterations,
# not the study's 2,000: PPO costs about 50 times REINFORCE per agent-step, so 2,000 iterations would bound each PPO
# panel at about 69 h of one core; at 100 the dry run bounds this spec at 7.2 h.
#   sb3-ppodice sweep run sweeps/stepsize_ppo_entropy.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_ppo_entropy.yml --out benchmarks/results/stepsize_ppo_entropy --workers 1
name: stepsize_ppo_entropy
kind: stepsize_batched
description: PPO (ent_coef 0) and REINFORCE, softmax x linear / MLP x Adam, 500 step sizes in [1e-8, 1e4], 100 iterations, no early stop
study:
  algorithms: [reinforce, ppo]
  policies: [softmax]
  approximators: [linear, mlp]
  optimizers: [adam]
  step_sizes: {low: 1.0e-8, high: 1.0e+4, n: 500}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 100
  final_return: true
  final_episodes: 300
  ent_coef: 0
