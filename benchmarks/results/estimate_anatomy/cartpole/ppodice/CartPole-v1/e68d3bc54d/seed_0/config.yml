run_id: ppodice/CartPole-v1/e68d3bc54d/seed_0
algo: ppodice
algo_class: sb3_ppodice.ppodice:PPODICE
env_id: CartPole-v1
seed: 0
n_timesteps: 100000
hyperparams:
  batch_size: 256
  clip_range: lin_0.2
  dice_lambda: target
  disc_activation_fn: torch.nn.ReLU
  disc_lr_factor: auto
  disc_lr_schedule: follow
  disc_max_grad_norm: 0.5
  disc_net_arch:
  - 64
  - 64
  disc_ortho_coef: 0.0001
  disc_recycle_threshold: 0.025
  disc_weight_decay: 0.0
  divergence: kl
  divergence_estimator: joint
  ent_coef: 0.0
  gae_lambda: 0.8
  gamma: 0.98
  initial_states: rollout
  lambda_quantile: 0.9
  learning_rate: lin_1.0e-3
  n_disc_steps: 1
  n_envs: 8
  n_epochs: 20
  n_steps: 32
  n_timesteps: 100000
  policy: MlpPolicy
  target_divergence: 0.1
source: sb3_ppodice/hyperparams/ppodice.yml [CartPole-v1]
