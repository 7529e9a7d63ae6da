# PPO hyperparameters, rl-baselines3-zoo format (selection: exact env id, else `atari`, else `default`;
# no merging; inheritance only through the YAML anchors below).
# Plain data: classes are dotted names, floats carry a dot and a signed exponent or `!!float`,
# `lin_<value>` is a linear schedule. Loaded and validated by sb3_ppodice.experiments.config.
#
# rl-zoo3 2.9.2 ships no -v5 MuJoCo entries (`--algo ppo --env Hopper-v5` falls back to its untuned
# `default:` without VecNormalize). The v5 entries below are the zoo's v4 (or v2) entries translated to v5
# unchanged: they were tuned by the zoo on v4, not re-tuned on v5 here.
#
# PPO vs PPO-DICE on MuJoCo: the default files start from DIFFERENT PPO bases. `--algo ppo` uses ppo.yml (the
# zoo's v4 recipes: e.g. Hopper 512 steps, 256-256 ReLU, tuned learning rates), `--algo ppodice` uses
# ppodice.yml (the paper's recipe: 2048 steps, 64-64 tanh, lin_3.0e-4, Adam eps 1e-5), so a difference between
# the two default runs is not PPO-DICE's alone. For a like-for-like comparison use the paper set for both:
#   sb3-ppodice-zoo train --algo ppo --conf-set paper --env Hopper-v5
#   sb3-ppodice-zoo train --algo ppodice --conf-set paper --env Hopper-v5
#
# Atari (`atari` block): use the `*NoFrameskip-v4` ids (e.g. PongNoFrameskip-v4), as the paper did: the block's
# AtariWrapper does the frame skip (4, max-pooled), no-op resets, episodic life, fire reset, 84x84 grey and reward
# clipping itself. ale-py's `ALE/*-v5` ids (e.g. ALE/Pong-v5) build frameskip=4 and sticky actions (p=0.25) into
# the env, so AtariWrapper would skip 4 more frames (16 per action): not the paper's setting.

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `default` (untuned)
default:
  n_timesteps: !!float 1e6
  policy: MlpPolicy

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `atari` (the usual AtariWrapper + 4-frame stack)
atari:
  env_wrapper:
    - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_envs: 8
  n_steps: 128
  n_epochs: 4
  batch_size: 256
  n_timesteps: !!float 1e7
  learning_rate: lin_2.5e-4
  clip_range: lin_0.1
  vf_coef: 0.5
  ent_coef: 0.01

# === Classic control and Box2D ===

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Pendulum-v1` (tuned by the zoo)
Pendulum-v1:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: 1.0e-3
  clip_range: 0.2
  use_sde: true
  sde_sample_freq: 4

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `CartPole-v1` (tuned by the zoo)
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_1.0e-3
  clip_range: lin_0.2

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `MountainCarContinuous-v0` (tuned by the zoo)
MountainCarContinuous-v0:
  normalize: true
  n_envs: 1
  n_timesteps: 20000
  policy: MlpPolicy
  batch_size: 256
  n_steps: 8
  gamma: 0.9999
  learning_rate: 7.77e-05
  ent_coef: 0.00429
  clip_range: 0.1
  n_epochs: 10
  gae_lambda: 0.9
  max_grad_norm: 5.0
  vf_coef: 0.19
  use_sde: true
  policy_kwargs:
    log_std_init: -3.29
    ortho_init: false

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `BipedalWalker-v3`
BipedalWalker-v3:
  normalize: true
  n_envs: 32
  n_timesteps: !!float 5e6
  policy: MlpPolicy
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.999
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: 3.0e-4
  clip_range: 0.18

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `BipedalWalkerHardcore-v3` (10e7 = 1e8 steps, as the zoo)
BipedalWalkerHardcore-v3:
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e8
  policy: MlpPolicy
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.001
  learning_rate: lin_2.5e-4
  clip_range: lin_0.2

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `LunarLanderContinuous-v3`
LunarLanderContinuous-v3:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01

# === MuJoCo v5 ===

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `HalfCheetah-v4` (tuned by the zoo on v4), translated to v5
HalfCheetah-v5:
  normalize: true
  n_envs: 1
  policy: MlpPolicy
  n_timesteps: !!float 1e6
  batch_size: 64
  n_steps: 512
  gamma: 0.98
  learning_rate: 2.0633e-05
  ent_coef: 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096
  policy_kwargs: &zoo-mujoco-policy
    log_std_init: -2.0
    ortho_init: false
    activation_fn: torch.nn.ReLU
    net_arch:
      pi: [256, 256]
      vf: [256, 256]

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Hopper-v4` (tuned by the zoo on v4), translated to v5
Hopper-v5:
  normalize: true
  n_envs: 1
  policy: MlpPolicy
  n_timesteps: !!float 1e6
  batch_size: 32
  n_steps: 512
  gamma: 0.999
  learning_rate: 9.80828e-05
  ent_coef: 0.00229519
  clip_range: 0.2
  n_epochs: 5
  gae_lambda: 0.99
  max_grad_norm: 0.7
  vf_coef: 0.835671
  policy_kwargs: *zoo-mujoco-policy

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Walker2d-v4` (tuned by the zoo on v4), translated to v5
Walker2d-v5:
  normalize: true
  n_envs: 1
  policy: MlpPolicy
  n_timesteps: !!float 1e6
  batch_size: 32
  n_steps: 512
  gamma: 0.99
  learning_rate: 5.05041e-05
  ent_coef: 0.000585045
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.95
  max_grad_norm: 1.0
  vf_coef: 0.871923

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Ant-v4` (the zoo's untuned MuJoCo defaults), translated to v5
Ant-v5: &mujoco-defaults
  normalize: true
  n_timesteps: !!float 1e6
  policy: MlpPolicy

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Humanoid-v4` (tuned by the zoo on v4), translated to v5
Humanoid-v5:
  normalize: true
  n_envs: 1
  policy: MlpPolicy
  n_timesteps: !!float 1e7
  batch_size: 256
  n_steps: 512
  gamma: 0.95
  learning_rate: 3.56987e-05
  ent_coef: 0.00238306
  clip_range: 0.3
  n_epochs: 5
  gae_lambda: 0.9
  max_grad_norm: 2.0
  vf_coef: 0.431892
  policy_kwargs: *zoo-mujoco-policy

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `InvertedPendulum-v2` (tuned by the zoo on v2), translated to v5
InvertedPendulum-v5:
  normalize: true
  n_envs: 1
  policy: MlpPolicy
  n_timesteps: !!float 1e6
  batch_size: 64  # > n_steps * n_envs = 32: one minibatch of 32, as the zoo ran it
  n_steps: 32
  gamma: 0.999
  learning_rate: 0.000222425
  ent_coef: 1.37976e-07
  clip_range: 0.4
  n_epochs: 5
  gae_lambda: 0.9
  max_grad_norm: 0.3
  vf_coef: 0.19816

# source: rl-zoo3 2.9.2 hyperparams/ppo.yml `Swimmer-v4` (tuned by the zoo on v4), translated to v5
Swimmer-v5:
  <<: *mujoco-defaults
  gamma: 0.9999
  n_envs: 4
  n_steps: 1024
  batch_size: 256
  learning_rate: 6.0e-4
  gae_lambda: 0.98
