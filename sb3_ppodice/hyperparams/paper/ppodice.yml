# PPO-DICE hyperparameters, paper protocol, rl-baselines3-zoo format (selection: exact env id, else `atari`, else `default`;
# no merging; inheritance only through the YAML anchors below). Plain data: classes are dotted names,
# floats carry a dot and a signed exponent or `!!float`, `lin_<value>` is a linear schedule.
#
# The paper's protocol (Touati, Zhang, Pineau, Vincent, UAI 2020, arXiv 2003.04108): ONE PPO recipe shared by
# PPO and PPO-DICE, translated to SB3 terms. paper/ppo.yml and paper/ppodice.yml hold the same PPO values
# (a test checks it); paper/ppodice.yml adds the PPO-DICE keys at the paper's values.
# MuJoCo: the authors' script (Kostrikov's pytorch-a2c-ppo-acktr-gail defaults), 1M steps.
# Atari: the paper's Atari table / the authors' Atari script, 10M steps.
# Envs the paper did not run get its MuJoCo recipe unchanged (said on each entry).
#
# Atari (`atari` block): use the `*NoFrameskip-v4` ids (e.g. PongNoFrameskip-v4), as the paper did: the block's
# AtariWrapper does the frame skip (4, max-pooled), no-op resets, episodic life, fire reset, 84x84 grey and reward
# clipping itself. ale-py's `ALE/*-v5` ids (e.g. ALE/Pong-v5) build frameskip=4 and sticky actions (p=0.25) into
# the env, so AtariWrapper would skip 4 more frames (16 per action): not the paper's setting.

# source: the authors' MuJoCo script as it ran (facebookresearch/ppo-dice, Kostrikov's defaults), SB3 terms
default: &paper-mujoco
  normalize: true  # VecNormalize on observations and rewards (gamma taken from this entry)
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  learning_rate: lin_3.0e-4  # linearly decayed to 0
  n_steps: 2048
  batch_size: 64  # 32 minibatches per epoch, as the script ran (the paper's Table 2 prints 4: its Atari value)
  n_epochs: 10
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.25  # the authors' 0.5 on 0.5 * MSE; SB3's vf_coef multiplies the plain MSE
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
  divergence: kl  # Donsker-Varadhan KL, the paper's choice
  dice_lambda: adaptive  # per minibatch, the lambda_quantile of |A_hat|
  lambda_quantile: 0.9
  n_disc_steps: 5  # K (the authors' MuJoCo script ran K = 1)
  disc_lr_factor: 10.0  # c (the authors' code defaults to 1)
  disc_lr_schedule: follow  # c * the policy's current learning rate (the authors kept it constant)
  disc_net_arch: [64, 64]
  disc_activation_fn: torch.nn.ReLU
  disc_ortho_coef: 1.0e-4
  disc_max_grad_norm: 0.5
  disc_recycle_threshold: null  # no recycling of dormant units (neither the paper nor the authors)
  initial_states: rollout  # each rollout state serves as an initial state, as the authors ran
  divergence_estimator: joint  # the paper's: one discriminator on state-action pairs

# source: paper Atari table and the authors' Atari script (Kostrikov's PPO Atari settings), SB3 terms
atari:
  env_wrapper:  # the usual Atari wrappers (no-op reset, frame skip 4, episodic life, fire reset, 84x84, reward clip)
    - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_envs: 8
  n_steps: 128
  n_epochs: 4
  batch_size: 256  # 4 minibatches of 128 steps x 8 envs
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
      eps: 1.0e-5  # the authors' --eps default 1e-5 (Adam) applies to Atari too
  divergence: kl  # Donsker-Varadhan KL, the paper's choice
  dice_lambda: adaptive  # per minibatch, the lambda_quantile of |A_hat|
  lambda_quantile: 0.9
  n_disc_steps: 5  # K (the authors' MuJoCo script ran K = 1)
  disc_lr_factor: 10.0  # c (the authors' code defaults to 1)
  disc_lr_schedule: follow  # c * the policy's current learning rate (the authors kept it constant)
  disc_net_arch: [64, 64]
  disc_activation_fn: torch.nn.ReLU
  disc_ortho_coef: 1.0e-4
  disc_max_grad_norm: 0.5
  disc_recycle_threshold: null  # no recycling of dormant units (neither the paper nor the authors)
  initial_states: rollout  # each rollout state serves as an initial state, as the authors ran
  divergence_estimator: joint  # the paper's: one discriminator on state-action pairs
  disc_input: observation  # the authors' design: the discriminator's own Nature CNN (our default reads the policy's features)

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
HalfCheetah-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
Hopper-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
Walker2d-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
Ant-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
Humanoid-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
InvertedPendulum-v5:
  <<: *paper-mujoco

# source: the authors' MuJoCo script (the paper ran the v2 version of this task), on v5
Swimmer-v5:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
BipedalWalker-v3:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
BipedalWalkerHardcore-v3:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
LunarLanderContinuous-v3:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
Pendulum-v1:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
CartPole-v1:
  <<: *paper-mujoco

# source: not in the paper; its MuJoCo recipe unchanged (untuned here)
MountainCarContinuous-v0:
  <<: *paper-mujoco
