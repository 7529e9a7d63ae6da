"""Train PPODICE on Pendulum-v1 next to PPO, then save, reload and evaluate it.

python examples/basic_usage.py --steps 50000
"""

import argparse

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_ppodice import PPODICE


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)

    # the zoo's Pendulum-v1 PPO settings (one env)
    hyperparams = dict(n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, learning_rate=1e-3, use_sde=True)
    for algo in (PPO, PPODICE):
        model = algo("MlpPolicy", args.env, seed=args.seed, verbose=0, **hyperparams)
        model.learn(args.steps)
        mean, std = evaluate_policy(model, model.get_env(), n_eval_episodes=10, deterministic=True)
        print(f"{algo.__name__}: {mean:.1f} +- {std:.1f} over 10 deterministic episodes after {args.steps} steps")
        if isinstance(model, PPODICE):
            print(f"  last divergence estimate over the rollout: {model.logger.name_to_value['train/divergence']:.4f}")
            model.save("ppodice_pendulum")
            reloaded = PPODICE.load("ppodice_pendulum")
            print(f"  reloaded: K={reloaded.n_disc_steps}, c={reloaded.disc_lr_factor}, divergence={reloaded.divergence}")


if __name__ == "__main__":
    main()
