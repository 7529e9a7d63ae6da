# Screening version 0.2's defaults (1 of 2): CartPole-v1 with the zoo's settings, 5 seeds, 100k steps.
#   sb3-ppodice sweep run sweeps/screen_cartpole.yml --out benchmarks/results/screen_cartpole --workers 1 --order seed
# Every candidate pins its PPO-DICE values, so the runs mean the same whatever the defaults become. Both use the
# step budget of version 0.2 (disc_lr_factor auto: c * lr * n_epochs * n_minibatches * K = 0.15, docs/defaults.md),
# K = 1 (the authors' as-run value; the budget rule gives it 5x the c of K = 5, hence the same movement) and the
# recycling of dormant discriminator units (ReDo, threshold 0.025). They differ in lambda:
#   ppodice_target    dice_lambda target: one lambda per update, doubled / halved to hold the divergence near 0.1
#   ppodice_adaptive  the paper's per-minibatch lambda, the 0.9 quantile of |A_hat|
#   ppodice_chain     ppodice_target with divergence_estimator chain (the chain rule's estimate, docs/defaults.md),
#                     added later (finished runs are kept by their config hash, so adding an arm reruns nothing)
name: screen_cartpole
description: PPODICE 0.2 default candidates vs PPO, CartPole-v1, zoo settings, 5 seeds
n_timesteps: 100000
envs: [CartPole-v1]
seeds: [0, 1, 2, 3, 4]
evaluation: {freq: 10000, n_episodes: 5, deterministic: true}
diagnostics: true
algorithms:
  ppo: {}
  ppodice_target:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: &target
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      dice_lambda: target
      target_divergence: 0.1
      disc_recycle_threshold: 0.025
      divergence_estimator: joint  # version 0.2's estimate (the zoo file's "auto" is the chain rule since 0.3)
  ppodice_adaptive:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams:
      <<: *target
      dice_lambda: adaptive
  ppodice_chain:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams:
      <<: *target
      divergence_estimator: chain
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
