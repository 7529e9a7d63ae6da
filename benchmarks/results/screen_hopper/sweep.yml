# Screening version 0.2's defaults (2 of 2): Hopper-v5 with the paper's shared recipe, 3 seeds, 300k steps.
#   sb3-ppodice sweep run sweeps/screen_hopper.yml --out benchmarks/results/screen_hopper --workers 1 --order seed
# Every candidate pins its PPO-DICE values, so the runs mean the same whatever the defaults become. Both use the
# step budget of version 0.2 (disc_lr_factor auto: c * lr * n_epochs * n_minibatches * K = 0.15, docs/defaults.md),
# K = 1 (the authors' as-run value; the budget rule gives it 5x the c of K = 5, hence the same movement) and the
# recycling of dormant discriminator units (ReDo, threshold 0.025). They differ in lambda:
#   ppodice_target    dice_lambda target: one lambda per update, doubled / halved to hold the divergence near 0.1
#   ppodice_adaptive  the paper's per-minibatch lambda, the 0.9 quantile of |A_hat|
#   ppodice_chain     ppodice_target with divergence_estimator: chain (the policy's own KL per state in closed form
#                     plus a state-only discriminator; docs/defaults.md, "The chain rule"), added on 2026-12-24
name: screen_hopper
description: PPODICE 0.2 default candidates vs PPO, Hopper-v5, paper recipe, 3 seeds
n_timesteps: 300000
envs: [Hopper-v5]
seeds: [0, 1, 2]
evaluation: {freq: 10000, n_episodes: 5, deterministic: true}
diagnostics: true
algorithms:
  ppo: {hyperparams_file: ../hyperparams/paper/ppo.yml}
  ppodice_target:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: &target
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      dice_lambda: target
      target_divergence: 0.1
      disc_recycle_threshold: 0.025
  ppodice_adaptive:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      <<: *target
      dice_lambda: adaptive
  ppodice_chain:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams:
      <<: *target
      divergence_estimator: chain
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
