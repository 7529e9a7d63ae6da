#!/usr/bin/env bash
# Train PPODICE, PPO and TD3 on Hopper-v5 through rl-baselines3-zoo with this package's v5 hyperparameters
# (sb3_ppodice/hyperparams/{ppodice,ppo,td3}.yml; rl-zoo3 itself ships no -v5 MuJoCo entries).
# Needs the zoo extra: pip install "sb3-ppodice[zoo]". Everything after the algorithm and env is rl-zoo3's
# command line, unchanged (-n, --seed, --eval-freq, -params, -optimize, --vec-env subproc, -f ...); write
# --algo, --env, --conf-file and --conf-set in full (sb3-ppodice-zoo refuses abbreviations such as --alg).
# Runs land in logs/<algo>/Hopper-v5_<n>/ (model zip, evaluations.npz, Hopper-v5/config.yml, vecnormalize.pkl).
#
# NOTE: the default `--algo ppo` and `--algo ppodice` runs below start from DIFFERENT PPO bases on MuJoCo:
#   --algo ppo      -> hyperparams/ppo.yml: the zoo's Hopper-v4 recipe (512 steps, 256-256 ReLU, tuned lr)
#   --algo ppodice  -> hyperparams/ppodice.yml: the paper's recipe (2048 steps, 64-64 tanh, lin_3.0e-4, Adam eps 1e-5)
# so comparing those two runs does not isolate PPO-DICE. For a like-for-like PPO vs PPO-DICE comparison, use the
# paper set for both (one shared PPO recipe; PPO-DICE adds only its own keys): the two `--conf-set paper` commands
# at the end.
set -euo pipefail

SEED="${SEED:-0}"
STEPS="${STEPS:-1000000}"  # 1M steps, the paper's MuJoCo budget; e.g. STEPS=20000 for a smoke run
LOGS="${LOGS:-logs}"

# PPO-DICE: the paper's PPO recipe + the PPO-DICE keys (K=5, c=10, KL, adaptive lambda)
sb3-ppodice-zoo train --algo ppodice --env Hopper-v5 -n "$STEPS" --seed "$SEED" -f "$LOGS" --num-threads 1

# PPO: the zoo's Hopper-v4 entry translated to v5 (VecNormalize, 256-256 ReLU): a different PPO base from the above
sb3-ppodice-zoo train --algo ppo --env Hopper-v5 -n "$STEPS" --seed "$SEED" -f "$LOGS" --num-threads 1

# TD3: the zoo's MuJoCo settings (400-300, Gaussian noise 0.1, 10k warm-up steps)
sb3-ppodice-zoo train --algo td3 --env Hopper-v5 -n "$STEPS" --seed "$SEED" -f "$LOGS" --num-threads 1

# Like-for-like PPO vs PPO-DICE: the paper's protocol, one PPO recipe for both (hyperparams/paper/)
sb3-ppodice-zoo train --algo ppo --conf-set paper --env Hopper-v5 -n "$STEPS" --seed "$SEED" -f "$LOGS/paper" --num-threads 1
sb3-ppodice-zoo train --algo ppodice --conf-set paper --env Hopper-v5 -n "$STEPS" --seed "$SEED" -f "$LOGS/paper" --num-threads 1

# Watch the last PPO-DICE run (python -m sb3_ppodice.experiments.zoo works the same as sb3-ppodice-zoo)
python -m sb3_ppodice.experiments.zoo enjoy --algo ppodice --env Hopper-v5 -f "$LOGS" -n 1000 --no-render
