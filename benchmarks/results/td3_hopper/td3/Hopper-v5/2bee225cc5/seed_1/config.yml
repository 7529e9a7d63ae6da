run_id: td3/Hopper-v5/2bee225cc5/seed_1
algo: td3
algo_class: stable_baselines3:TD3
env_id: Hopper-v5
seed: 1
n_timesteps: 300000
hyperparams:
  batch_size: 256
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 10000
  n_timesteps: 300000
  noise_std: 0.1
  noise_type: normal
  policy: MlpPolicy
  policy_kwargs:
    net_arch:
    - 400
    - 300
  train_freq: 1
source: sb3_ppodice/hyperparams/td3.yml [Hopper-v5]
