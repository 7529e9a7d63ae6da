# The README's main job: is PPODICE better or more stable than PPO on CartPole-v1?
# 2 algorithms x 1 env x 3 seeds at the zoo's tuned CartPole settings (100k steps).
# About 6 minutes on 2 idle cores with 2 workers (8.5 minutes measured with other jobs on the machine):
#   sb3-ppodice sweep run sweeps/quick.yml --workers 2
# Hyperparameters: the selected entry of the shipped hyperparams/<algo>.yml (CartPole-v1), unchanged.
# Note: 3 seeds cannot give a Mann-Whitney p-value below 0.1; this sweep estimates effects, it cannot prove them.
name: quick
description: PPODICE vs PPO on CartPole-v1, zoo settings, 3 seeds
n_timesteps: 100000
envs: [CartPole-v1]
seeds: [0, 1, 2]
evaluation:
  freq: 10000          # timesteps between deterministic evaluations
  n_episodes: 5        # CartPole's deterministic returns vary little; 10 would add ~10 s per run
  deterministic: true
diagnostics: true
algorithms:
  ppo: {}
  ppodice: {}
comparisons:
  baseline: ppodice
  metric: final_eval_return
bootstrap:
  n_resamples: 2000
  seed: 0
