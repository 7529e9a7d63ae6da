run_id: ppodice/BipedalWalker-v3/a6e79579b6/seed_0
algo: ppodice
algo_class: sb3_ppodice.ppodice:PPODICE
env_id: BipedalWalker-v3
seed: 0
n_timesteps: 5000000
hyperparams:
  batch_size: 64
  clip_range: 0.18
  dice_lambda: adaptive
  disc_activation_fn: torch.nn.ReLU
  disc_lr_factor: auto
  disc_lr_schedule: follow
  disc_max_grad_norm: 0.5
  disc_net_arch:
  - 64
  - 64
  disc_ortho_coef: 0.0001
  disc_weight_decay: 0.0
  divergence: kl
  ent_coef: 0.0
  gae_lambda: 0.95
  gamma: 0.999
  initial_states: rollout
  lambda_quantile: 0.9
  learning_rate: 0.0003
  n_disc_steps: 5
  n_envs: 32
  n_epochs: 10
  n_steps: 2048
  n_timesteps: 5000000
  normalize: true
  policy: MlpPolicy
source: sb3_ppodice/hyperparams/ppodice.yml [BipedalWalker-v3]
