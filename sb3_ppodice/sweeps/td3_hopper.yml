# The TD3 reference beside the PPO-family curves of sweeps/mujoco_v5.yml, clearly labelled with
# its budget: Hopper-v5, the shipped TD3 entry (hyperparams/td3.yml, the zoo's MuJoCo settings), 3 seeds x 300k
# steps, the same evaluation protocol. TD3 ran at 55-70 steps/s on one core here on 2026-12-21 (seed 0: 70 min;
# two at a time are no slower each): about 1.2-1.5 h per run, so start the runs left at the beginning of a sitting.
#   sb3-ppodice sweep run sweeps/td3_hopper.yml --dry-run
#   sb3-ppodice sweep run sweeps/td3_hopper.yml --out benchmarks/results/td3_hopper --workers 1
name: td3_hopper
description: TD3 reference on Hopper-v5, shipped entry, 3 seeds x 300k steps
n_timesteps: 300000
envs: [Hopper-v5]
seeds: [0, 1, 2]
evaluation: {freq: 10000, n_episodes: 10, deterministic: true}
diagnostics: true
algorithms:
  td3: {}
bootstrap: {n_resamples: 2000, seed: 0}
