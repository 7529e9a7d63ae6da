run_id: ppo/CartPole-v1/b6e1156103/seed_0
algo: ppo
algo_class: stable_baselines3:PPO
env_id: CartPole-v1
seed: 0
n_timesteps: 100000
hyperparams:
  batch_size: 256
  clip_range: lin_0.2
  ent_coef: 0.0
  gae_lambda: 0.8
  gamma: 0.98
  learning_rate: lin_1.0e-3
  n_envs: 8
  n_epochs: 20
  n_steps: 32
  n_timesteps: 100000
  policy: MlpPolicy
source: sb3_ppodice/hyperparams/ppo.yml [CartPole-v1]
