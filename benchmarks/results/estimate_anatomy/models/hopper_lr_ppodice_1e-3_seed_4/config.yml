run_id: ppodice/Hopper-v5/2ddfbbba2a/seed_4
algo: ppodice
algo_class: sb3_ppodice.PPODICE
env_id: Hopper-v5
seed: 4
n_timesteps: 1000000
hyperparams:
  batch_size: 64
  clip_range: 0.2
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
  divergence: kl
  divergence_estimator: joint
  ent_coef: 0.0
  gae_lambda: 0.95
  gamma: 0.99
  initial_states: rollout
  lambda_quantile: 0.9
  learning_rate: lin_1.0e-3
  max_grad_norm: 0.5
  n_disc_steps: 1
  n_envs: 1
  n_epochs: 10
  n_steps: 2048
  n_timesteps: 1000000
  normalize: true
  normalize_advantage: true
  policy: MlpPolicy
  policy_kwargs:
    activation_fn: torch.nn.Tanh
    log_std_init: 0.0
    net_arch:
      pi:
      - 64
      - 64
      vf:
      - 64
      - 64
    optimizer_kwargs:
      eps: 1.0e-05
    ortho_init: true
  target_divergence: 0.1
  vf_coef: 0.25
source: sb3_ppodice/hyperparams/paper/ppodice.yml [Hopper-v5]
