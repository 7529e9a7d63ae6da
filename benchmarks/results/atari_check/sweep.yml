# A learning check on one Atari game: PPO against PPODICE at its default for image observations
# (disc_input: auto, i.e. an MLP on the policy's detached CNN features; docs/defaults.md, "Image observations").
# Both run the paper's Atari PPO recipe (8 envs x 128 steps, 4 epochs, minibatch 256, lr 2.5e-4 decayed, clip 0.1,
# ent 0.01, AtariWrapper, frame stack 4): PPO from paper/ppo.yml, PPODICE from the shipped ppodice.yml `atari`
# entry (the same PPO keys, a test checks it, plus our PPO-DICE defaults). 2 seeds, 1M steps: descriptive, far
# from the paper's Table 1 protocol (10 seeds, 10M steps; sweeps/atari_table1.yml).
#   sb3-ppodice sweep run sweeps/atari_check.yml --dry-run
#   sb3-ppodice sweep run sweeps/atari_check.yml --out benchmarks/results/atari_check --workers 1 --order seed
name: atari_check
description: PPO vs PPODICE (image default) on Breakout, paper Atari settings, 2 seeds, 1M steps
n_timesteps: !!float 1e6
envs: [BreakoutNoFrameskip-v4]
seeds: [0, 1]
evaluation: {freq: 100000, n_episodes: 10, deterministic: false}
diagnostics: true
checkpoint_freq: 100000
algorithms:
  ppo: {hyperparams_file: ../hyperparams/paper/ppo.yml}
  ppodice:
    class: sb3_ppodice.PPODICE
comparisons:
  baseline: ppo
  metric: final_eval_return
bootstrap: {n_resamples: 2000, seed: 0}
