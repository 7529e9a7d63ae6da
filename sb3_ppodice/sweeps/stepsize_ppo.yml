# The step-size study's PPO check on the batched engine: does the cliff appear for PPO too?
# PPO's update as SB3 implements it, with the study's settings (50 whole episodes per iteration, 10 epochs of minibatches of 64,
# clip 0.2, GAE lambda = 1, gamma = 1, value loss 0.5, gradient norm 0.5, advantages normalised per minibatch) x
# softmax x linear / 2 x 32 ReLU x SGD / RMSprop / Adam, 100 step sizes drawn log-uniformly in [1e-8, 1e4].
# PPO costs about 50 times REINFORCE per step (every minibatch updates every agent's optimiser state), hence fewer
# agents and a 200-iteration cap:
#   sb3-ppodice sweep run sweeps/stepsize_ppo.yml --dry-run
#   sb3-ppodice sweep run sweeps/stepsize_ppo.yml --out benchmarks/results/stepsize_ppo --workers 2
name: stepsize_ppo
kind: stepsize_batched
description: PPO, softmax x linear / MLP x SGD / RMSprop / Adam, 100 log-uniform step sizes in [1e-8, 1e4], 200 iterations
study:
  algorithms: [ppo]
  policies: [softmax]
  approximators: [linear, mlp]
  optimizers: [sgd, rmsprop, adam]
  step_sizes: {low: 1.0e-8, high: 1.0e+4, n: 100}
  seed: 0
  n_episodes: 50
  threshold: 5.0
  max_iterations: 200
