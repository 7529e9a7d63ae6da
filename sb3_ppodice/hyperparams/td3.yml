# TD3 hyperparameters, rl-baselines3-zoo format (selection: exact env id, else `atari`, else `default`;
# no merging; inheritance only through the YAML anchors below). Plain data, see ppo.yml.
# The -v5 entries are the zoo's v4 MuJoCo entries translated unchanged (not re-tuned on v5 here).
# No `atari` and no CartPole-v1 entry: TD3 needs a continuous (Box) action space.

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `default` (untuned)
default:
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1

# === Classic control and Box2D ===

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Pendulum-v1`
Pendulum-v1:
  n_timesteps: 20000
  policy: MlpPolicy
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
  gradient_steps: 1
  train_freq: 1
  learning_rate: 1.0e-3
  policy_kwargs: &td3-400-300
    net_arch: [400, 300]

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `MountainCarContinuous-v0` (tuned by the zoo)
MountainCarContinuous-v0:
  n_timesteps: 300000
  policy: MlpPolicy
  noise_type: ornstein-uhlenbeck
  noise_std: 0.5
  gradient_steps: 1
  train_freq: 1
  learning_rate: 1.0e-3
  batch_size: 256
  policy_kwargs: *td3-400-300

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `LunarLanderContinuous-v3`
LunarLanderContinuous-v3: &box2d-defaults
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
  gradient_steps: 1
  train_freq: 1
  learning_rate: 1.0e-3
  policy_kwargs: *td3-400-300

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `BipedalWalker-v3`
BipedalWalker-v3:
  <<: *box2d-defaults
  n_timesteps: !!float 1e6

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `BipedalWalkerHardcore-v3` (marked "to be tuned" by the zoo)
BipedalWalkerHardcore-v3:
  n_timesteps: !!float 1e7
  policy: MlpPolicy
  gamma: 0.99
  buffer_size: 1000000
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
  batch_size: 256
  train_freq: 1
  learning_rate: lin_7.0e-4
  policy_kwargs: *td3-400-300

# === MuJoCo v5 ===

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `HalfCheetah-v4` (the zoo's MuJoCo settings), translated to v5
HalfCheetah-v5: &mujoco-defaults
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  learning_rate: 1.0e-3
  batch_size: 256
  policy_kwargs: *td3-400-300

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Hopper-v4`, translated to v5
Hopper-v5:
  <<: *mujoco-defaults

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Walker2d-v4`, translated to v5
Walker2d-v5:
  <<: *mujoco-defaults

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Ant-v4`, translated to v5
Ant-v5:
  <<: *mujoco-defaults

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Humanoid-v4`, translated to v5
Humanoid-v5:
  <<: *mujoco-defaults
  n_timesteps: !!float 2e6

# source: untuned default, not yet tuned here (the zoo has no TD3 InvertedPendulum entry: its MuJoCo settings)
InvertedPendulum-v5:
  <<: *mujoco-defaults

# source: rl-zoo3 2.9.2 hyperparams/td3.yml `Swimmer-v4` (tuned by the zoo on v4), translated to v5
Swimmer-v5:
  <<: *mujoco-defaults
  gamma: 0.9999
