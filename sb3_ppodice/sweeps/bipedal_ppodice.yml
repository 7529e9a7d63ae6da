# One PPODICE run on BipedalWalker-v3 aimed at the "solved" bar (mean > 300 over 100
# deterministic episodes), our defaults and the shipped entry (hyperparams/ppodice.yml: the zoo's PPO settings,
# 32 envs x 2048 steps, VecNormalize, 5M steps). For reference, the zoo's PPO reached 287.9 after 5M steps.
#   sb3-ppodice sweep run sweeps/bipedal_ppodice.yml --out benchmarks/results/bipedal_ppodice --workers 1
# then the verdict, with the run's VecNormalize statistics:
#   sb3-ppodice evaluate benchmarks/results/bipedal_ppodice/ppodice/BipedalWalker-v3/<hash>/seed_0/model.zip --episodes 100
name: bipedal_ppodice
description: PPODICE on BipedalWalker-v3, shipped entry, 5M steps, 1 seed
n_timesteps: !!float 5e6
envs: [BipedalWalker-v3]
seeds: [0]
evaluation: {freq: 50000, n_episodes: 10, deterministic: true}
diagnostics: true
# about 1.3 h on one core here (measured: 4,514 s, beside a TD3 run on the other core); an interrupted run resumes
# from its last checkpoint
checkpoint_freq: 250000
algorithms:
  ppodice: {}
