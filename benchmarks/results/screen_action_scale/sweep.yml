# A screen of disc_action_scale="policy_std" where the estimate fails most: Hopper-v5 at lr 3e-3 (sweeps/hopper_lr.yml),
# where PPO's per-update KL is about 0.35 after 100k steps while the estimate after an update falls below 0.001 as the
# policy's standard deviation shrinks (docs/results.md, the high-learning-rate section). The same entry as
# hopper_lr's ppodice (version 0.2's defaults pinned) at lr 3e-3, with the discriminator reading the actions divided
# by the rollout policy's standard deviation; ppodice_constant also keeps the discriminator's rate constant. Compare its progress.csv with
# benchmarks/results/hopper_lr/ppodice/Hopper-v5/ec234f2733/seed_<n> at equal timesteps: `python -m
# devtools.docs.defaults` reads both (docs/defaults.md, "Action scale").
#   sb3-ppodice sweep run sweeps/screen_action_scale.yml --out benchmarks/results/screen_action_scale --workers 1 --order seed
name: screen_action_scale
description: PPODICE with the discriminator's actions scaled by the policy's std, Hopper-v5 at lr 3e-3, 1M steps
n_timesteps: !!float 1e6
envs: [Hopper-v5]
seeds: [0]  # a one-seed screen: the estimate against PPO's approx_kl over training, not a return comparison
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
checkpoint_freq: 100000
algorithms:
  ppodice:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      learning_rate: lin_3.0e-3
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
      disc_action_scale: policy_std
  # the same with the discriminator's rate held at its initial value (the authors' schedule), so that its movement
  # per update does not shrink with the policy's decaying rate either
  ppodice_constant:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      learning_rate: lin_3.0e-3
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: constant
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
      disc_action_scale: policy_std
bootstrap: {n_resamples: 2000, seed: 0}
