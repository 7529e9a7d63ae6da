# Which part of the chain rule's policy term makes it end far below PPO on Hopper-v5 at learning rate 1e-3
# (docs/defaults.md, "The chain rule at 1M": its three seeds at 1,537, 881 and 1,355 against PPO's 2,774-3,572,
# with a term of about 1 % of PPO's gradient). sweeps/hopper_lr.yml's chain arm at 1e-3 (the 0.2 defaults with
# divergence_estimator: chain, the paper's recipe), with one part of the term left out of the policy's gradient
# (benchmarks/chain_ablation.py; the estimate, lambda and the discriminator as in the chain arm). Seeds 0-2, the
# seeds of the chain arm's finished runs; PPO's and the chain arm's runs are in benchmarks/results/hopper_lr.
#   PYTHONPATH=. sb3-ppodice sweep run benchmarks/chain_ablation.yml --out benchmarks/results/chain_ablation --order seed
name: chain_ablation
description: the chain rule's KL part and state part one at a time, Hopper-v5 at lr 1e-3, paper recipe, 3 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [Hopper-v5]
seeds: [0, 1, 2]
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
checkpoint_freq: 100000
algorithms:
  chain_kl_only:
    class: benchmarks.chain_ablation.ChainPolicyKLOnly
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: &chain
      learning_rate: lin_1.0e-3
      dice_lambda: target
      target_divergence: 0.1
      n_disc_steps: 1
      disc_lr_factor: auto
      disc_lr_schedule: follow
      disc_activation_fn: torch.nn.ReLU
      disc_recycle_threshold: 0.025
      divergence_estimator: chain
  chain_state_only:
    class: benchmarks.chain_ablation.ChainStateOnly
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: *chain
bootstrap: {n_resamples: 2000, seed: 0}
