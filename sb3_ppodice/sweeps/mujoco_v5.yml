# Version note: these runs were made by version 0.1, whose defaults and disc_lr_factor="auto" (now "per_sample")
# differ from today's; hyperparams/ppodice.yml and paper/ppodice.yml have changed since, so rerunning this spec plans
# new ids for its two PPODICE entries (its PPO runs keep theirs).
# Version 0.2's defaults on the same envs and seeds: sweeps/mujoco_v5_02.yml.
# The published comparison: PPO vs PPODICE on MuJoCo v5, 5 seeds at 1M steps, the paper's shared recipe.
# 3 algorithms x 2 envs x 5 seeds = 30 runs, about 8 h on 2 cores: run it in the background over several sittings,
# seed first so that a stopped sweep holds comparable sets of seeds (finished runs are kept, unfinished ones rerun):
#   sb3-ppodice sweep run sweeps/mujoco_v5.yml --out benchmarks/results/mujoco_v5 --workers 2 --order seed
# PPO part: the paper's shared recipe (lr 3e-4 linearly decayed, 2048 x 1 env, 10 epochs, minibatch 64, clip 0.2,
# GAE 0.95, gamma 0.99, entropy 0, vf_coef 0.25, VecNormalize): hyperparams/paper/ppo.yml for PPO, the MuJoCo
# entries of hyperparams/ppodice.yml (the same PPO keys, a test checks it) for PPODICE.
# ppodice: our defaults. On this recipe they are the paper's stated values (K 5, disc_lr_factor auto = 10 up to the last bit,
# ReLU; docs/defaults.md), so the paper's values are not run separately. ppodice_authors: the authors' code as it
# ran (K 1, c 1, constant discriminator learning rate).
name: mujoco_v5
description: PPO vs PPODICE on MuJoCo v5, paper recipe, 5 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [Hopper-v5, HalfCheetah-v5]
seeds: [0, 1, 2, 3, 4]
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
algorithms:
  ppo: {hyperparams_file: ../hyperparams/paper/ppo.yml}
  ppodice: {}
  ppodice_authors:
    class: sb3_ppodice.PPODICE
    hyperparams_file: ../hyperparams/paper/ppodice.yml
    hyperparams: {n_disc_steps: 1, disc_lr_factor: 1.0, disc_lr_schedule: constant}
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
