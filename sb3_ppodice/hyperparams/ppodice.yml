# PPO-DICE hyperparameters, rl-baselines3-zoo format (selection: exact env id, else `atari`, else `default`;
# no merging; inheritance only through the YAML anchors below). Plain data, see ppo.yml.
#
# Where the paper ran PPO-DICE (MuJoCo, Atari) an entry starts from the paper's PPO recipe (the authors'
# script, in SB3 terms; see paper/ppodice.yml); elsewhere from the zoo's PPO entry for that env (as in ppo.yml).
# The PPO-DICE keys are explicit, at our defaults (the `default` block's anchor), in every entry; they were chosen
# by a measured comparison on CartPole-v1 and Hopper-v5 (docs/defaults.md), no entry was tuned per env.
# The MuJoCo v5 and `atari` entries have the paper's PPO recipe (the same PPO keys as paper/ppodice.yml, a test
# checks it); paper/ppodice.yml keeps the paper's stated PPO-DICE values (K = 5, c = 10, adaptive lambda, no
# recycling). Version 0.2's defaults differ from them on purpose (docs/defaults.md, docs/algorithm.md).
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

# source: our PPO-DICE defaults (chosen by measurement, docs/defaults.md; the paper's stated values are in
# paper/ppodice.yml) on the zoo's untuned PPO `default`
default: &dice-paper
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  divergence: kl  # Donsker-Varadhan KL, the paper's choice
  dice_lambda: target  # one lambda per update, doubled / halved to hold the divergence near target_divergence
  target_divergence: 0.1
  lambda_quantile: 0.9  # the paper's per-minibatch lambda (dice_lambda: adaptive) only
  n_disc_steps: 1  # K, the authors' as-run value (the paper's: 5)
  disc_lr_factor: auto  # c * lr * (Adam steps per update: n_epochs * minibatches * K) = 0.15, times 64 / fan_in past 64 inputs (docs/defaults.md)
  disc_lr_schedule: follow  # c * the policy's current learning rate (the authors kept it constant)
  disc_net_arch: [64, 64]
  disc_activation_fn: torch.nn.ReLU
  disc_ortho_coef: 1.0e-4
  disc_max_grad_norm: 0.5
  disc_weight_decay: 0.0
  disc_recycle_threshold: 0.025  # ReDo: recycle units whose activity is <= 2.5 % of their layer's mean
  initial_states: rollout  # each rollout state serves as an initial state, as the authors ran
  divergence_estimator: joint  # one discriminator on state-action pairs ("chain": the KL's chain rule, docs/defaults.md)

# source: paper Atari table and the authors' Atari script (PPO part in SB3 terms), as paper/ppodice.yml `atari`
# (the same PPO keys, a test checks it) + our PPO-DICE defaults
atari:
  <<: *dice-paper
  disc_input: auto  # on images: an MLP on the policy's detached CNN features, not a second CNN (docs/defaults.md)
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
  clip_range: 0.1
  ent_coef: 0.01
  vf_coef: 0.25  # the authors' 0.5 on 0.5 * MSE
  gamma: 0.99
  gae_lambda: 0.95
  max_grad_norm: 0.5
  policy_kwargs:
    optimizer_kwargs:
      eps: 1.0e-5  # the authors' --eps default 1e-5 (Adam), Atari included

# === Classic control and Box2D: the zoo's PPO entry + the PPO-DICE keys ===

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `Pendulum-v1` (tuned by the zoo for PPO)
Pendulum-v1:
  <<: *dice-paper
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

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `CartPole-v1` (tuned by the zoo for PPO)
CartPole-v1:
  <<: *dice-paper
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

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `MountainCarContinuous-v0` (tuned by the zoo for PPO)
MountainCarContinuous-v0:
  <<: *dice-paper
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

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `BipedalWalker-v3`
BipedalWalker-v3:
  <<: *dice-paper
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

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `BipedalWalkerHardcore-v3` (10e7 = 1e8 steps, as the zoo)
BipedalWalkerHardcore-v3:
  <<: *dice-paper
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

# source: PPO part from rl-zoo3 2.9.2 hyperparams/ppo.yml `LunarLanderContinuous-v3`
LunarLanderContinuous-v3:
  <<: *dice-paper
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01

# === MuJoCo v5: the paper's PPO recipe (the authors' MuJoCo script, SB3 terms) + the PPO-DICE keys ===

# source: the authors' MuJoCo script (Kostrikov's defaults, paper protocol), copied from paper/ppodice.yml
# `default` (the same PPO keys, a test checks it) + our PPO-DICE defaults; paper ran v2
HalfCheetah-v5: &paper-mujoco
  <<: *dice-paper
  normalize: true
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  learning_rate: lin_3.0e-4
  n_steps: 2048
  batch_size: 64
  n_epochs: 10
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.25  # the authors' 0.5 on 0.5 * MSE
  gamma: 0.99
  gae_lambda: 0.95
  max_grad_norm: 0.5
  normalize_advantage: true  # deviation: SB3 normalises per minibatch, the authors over the whole rollout
  policy_kwargs:  # Kostrikov's MLPBase: separate 64-64 tanh actor and critic, orthogonal init, Adam eps 1e-5
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    activation_fn: torch.nn.Tanh
    ortho_init: true
    log_std_init: 0.0
    optimizer_kwargs:
      eps: 1.0e-5

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
Hopper-v5:
  <<: *paper-mujoco

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
Walker2d-v5:
  <<: *paper-mujoco

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
Ant-v5:
  <<: *paper-mujoco

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
Humanoid-v5:
  <<: *paper-mujoco

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
InvertedPendulum-v5:
  <<: *paper-mujoco

# source: as HalfCheetah-v5 (the authors' MuJoCo script + the PPO-DICE keys); paper ran v2
Swimmer-v5:
  <<: *paper-mujoco
