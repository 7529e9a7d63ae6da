# The calibration of the joint estimate at the zoo's CartPole-v1 settings (the README's quick job), and the output
# penalty that holds the discriminator's rarely-seen directions (docs/defaults.md, "Calibration: the estimate on
# rare states"). PPODICE only (PPO's runs are in the quick sweep), 3 seeds, 100k steps; the health check logs the
# held-out estimate (true value 0) and its effective sample size (train/divergence_ess) before every update.
#   sb3-ppodice sweep run benchmarks/estimate_anatomy_cartpole.yml --out benchmarks/results/estimate_anatomy/cartpole --workers 1
name: estimate_anatomy_cartpole
description: held-out estimate and its ESS on CartPole-v1 (zoo settings), without and with the output penalty
n_timesteps: 100000
envs: [CartPole-v1]
seeds: [0, 1, 2]
evaluation: {freq: 10000, n_episodes: 5, deterministic: true}
diagnostics: false
algorithms:
  ppodice: {}
  ppodice_penalty001:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml  # the shipped CartPole-v1 entry, as `ppodice: {}` reads it
    hyperparams: {disc_output_penalty: 0.01}
  ppodice_penalty01:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/ppodice.yml
    hyperparams: {disc_output_penalty: 0.1}
