run_id: ppo/Hopper-v5/621ac03b90/seed_4
algo: ppo
algo_class: stable_baselines3:PPO
env_id: Hopper-v5
seed: 4
n_timesteps: 1000000
hyperparams:
  batch_size: 64
  clip_range: 0.2
  ent_coef: 0.0
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: lin_3.0e-3
  max_grad_norm: 0.5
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
  vf_coef: 0.25
source: sb3_ppodice/hyperparams/paper/ppo.yml [Hopper-v5]
