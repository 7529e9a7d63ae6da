"""
What the regulariser does in the first updates of a run: the discriminator's movement and health, and the
regulariser's gradient against PPO's own.

Per update it records:

* ``c``, the discriminator's learning rate and its Adam steps; the rule's predicted movement ``lr_disc * steps``;
* the measured movement: the path length (sum over the minibatches of the mean ``|delta psi|`` of their K steps)
  and the displacement (mean ``|psi_after - psi_before|``) of the discriminator's weights;
* the health keys (held-out estimate, active fraction) and the post-update whole-rollout estimate;
* lambda, and per minibatch the norms of the gradients of PPO's loss and of ``lambda * D`` on the actor's
  parameters (before clipping; the value head and critic network left out), and their cosine; with
  ``divergence_estimator="chain"`` also the norms of ``lambda`` times each of its two parts (the closed-form policy
  KL, and the state part through the probability ratios).

``--checkpoint`` starts the updates from a run's checkpoint folder (its ``model.zip`` and ``vecnormalize.pkl``, as
the sweep runner writes them) instead of a new model, so that the same numbers can be read late in a run.

    python benchmarks/regularizer_probe.py --recipe hopper --updates 10 --set disc_lr_factor=per_sample
    python benchmarks/regularizer_probe.py --recipe all --updates 5 --out probe.csv
    python benchmarks/regularizer_probe.py --recipe hopper --updates 5 \
        --checkpoint benchmarks/results/hopper_lr/ppodice_chain/Hopper-v5/21cfbba35c/seed_3/checkpoint-401408

Recipes: ``cartpole`` (the shipped CartPole-v1 entry: the zoo's PPO settings), ``hopper`` / ``halfcheetah``
(the shipped MuJoCo v5 entries: the paper's recipe), and the short-budget probes ``identity`` /
``identity_multidiscrete`` / ``identity_multibinary`` (:mod:`benchmarks.short_budget`'s settings).
"""

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml

RECIPES = ("cartpole", "hopper", "halfcheetah", "identity", "identity_multidiscrete", "identity_multibinary")
_ENV_IDS = {"cartpole": "CartPole-v1", "hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5"}
#: The training budget each recipe's schedules are laid out over (the probe stops after its updates): the zoo's
#: CartPole, the paper's MuJoCo runs, the short-budget probes of ``short_budget.py``
HORIZONS = {"cartpole": 100_000, "hopper": 1_000_000, "halfcheetah": 1_000_000}


def load_checkpoint(recipe: str, seed: int, folder: str | Path) -> Any:
    """A run's PPODICE model from its checkpoint folder, on a new env of the recipe (normalised as saved)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_ppodice import PPODICE

    folder = Path(folder)
    if recipe not in _ENV_IDS:
        raise SystemExit(f"--checkpoint needs one of the recipes {sorted(_ENV_IDS)}, got {recipe!r}")
    if not (folder / "model.zip").is_file():
        raise SystemExit(f"--checkpoint {str(folder)!r}: no model.zip in it (a checkpoint-<timesteps> folder of a run)")
    env: Any = make_vec_env(_ENV_IDS[recipe], n_envs=1, seed=seed)
    if (folder / "vecnormalize.pkl").is_file():
        env = VecNormalize.load(str(folder / "vecnormalize.pkl"), env)
    return PPODICE.load(folder / "model.zip", env=env, device="cpu")


def build(recipe: str, seed: int, overrides: dict[str, Any]) -> Any:
    """The PPODICE model of a recipe, with ``overrides`` on its PPO-DICE keys."""
    if recipe in _ENV_IDS:
        from sb3_ppodice.experiments import config

        model, _ = config.make_model("ppodice", _ENV_IDS[recipe], overrides=overrides, seed=seed, device="cpu")
        return model
    import short_budget

    return short_budget.make_model("ppodice", recipe, seed, overrides)


def _flat_grad(params: list[th.Tensor]) -> th.Tensor:
    return th.cat([(p.grad if p.grad is not None else th.zeros_like(p)).reshape(-1) for p in params])


def _split_chain_term(model: Any, policy_params: list[th.Tensor], pending: dict[str, th.Tensor]) -> None:
    """Wrap the chain rule's surrogate so that each minibatch leaves the gradients of its two parts in ``pending``."""
    original_surrogate = model._chain_surrogate

    def chain_surrogate(batch: Any, ratio: th.Tensor, kl: th.Tensor) -> tuple[float, th.Tensor]:
        divergence, surrogate = original_surrogate(batch, ratio, kl)
        # the state part's gradient is the surrogate's less the closed-form KL's (as benchmarks/chain_ablation.py)
        parts = {"kl_norm": kl.mean(), "state_norm": surrogate - kl.mean()}
        for key, part in parts.items():
            grads = th.autograd.grad(part, policy_params, retain_graph=True, allow_unused=True)
            pending[key] = th.cat(
                [(g if g is not None else th.zeros_like(p)).reshape(-1) for g, p in zip(grads, policy_params)]
            )
        return divergence, surrogate

    model._chain_surrogate = chain_surrogate


def probe(
    recipe: str, seed: int, updates: int, overrides: dict[str, Any], checkpoint: str | Path | None = None
) -> list[dict[str, float]]:
    """Run ``updates`` updates (from ``checkpoint`` if given) and return one row per update."""
    from sb3_ppodice.ppodice import ppodice as ppodice_module

    if checkpoint is not None and overrides:
        raise SystemExit("--checkpoint takes the run's own settings: --set cannot be combined with it")
    model = build(recipe, seed, overrides) if checkpoint is None else load_checkpoint(recipe, seed, checkpoint)
    trainer = model.disc_trainer
    policy_params = [p for p in model.policy.parameters() if p.requires_grad]
    # the regulariser reaches the actor only: compare it with PPO's gradient on the actor's parameters
    critic = {id(p) for name, p in model.policy.named_parameters() if "value_net" in name or "mlp_extractor.value_net" in name}
    actor_mask = th.cat([th.full((p.numel(),), id(p) not in critic) for p in policy_params])
    disc_params = list(model.discriminator.parameters())
    keys = ("path", "reg_norm", "ppo_norm", "cosine", "kl_norm", "state_norm")
    per_update: dict[str, list[float]] = {key: [] for key in keys}
    pending_reg: list[th.Tensor] = []
    #: the chain rule's two parts of the term, unscaled, of the minibatch in flight
    pending_parts: dict[str, th.Tensor] = {}

    if model.divergence_estimator == "chain":
        _split_chain_term(model, policy_params, pending_parts)

    original_train_steps = trainer.train_steps

    def train_steps(batch: Any, n_steps: int) -> float:
        before = th.cat([p.detach().reshape(-1).clone() for p in disc_params])
        loss = original_train_steps(batch, n_steps)
        after = th.cat([p.detach().reshape(-1) for p in disc_params])
        per_update["path"].append(float((after - before).abs().mean()))
        return loss

    trainer.train_steps = train_steps  # type: ignore[method-assign]

    original_step = model._regularizer_step

    def regularizer_step(*args: Any, **kwargs: Any) -> th.Tensor | None:
        term = original_step(*args, **kwargs)
        if term is not None:
            grads = th.autograd.grad(term, policy_params, retain_graph=True, allow_unused=True)
            pending_reg.append(
                th.cat([(g if g is not None else th.zeros_like(p)).reshape(-1) for g, p in zip(grads, policy_params)])
            )
            logs = kwargs["logs"] if "logs" in kwargs else args[5]
            for key, grad in pending_parts.items():
                per_update[key].append(float(logs.lambdas[-1] * grad[actor_mask].norm()))
        pending_parts.clear()
        return term

    model._regularizer_step = regularizer_step  # type: ignore[method-assign]

    original_clip = ppodice_module.th.nn.utils.clip_grad_norm_

    def clip_grad_norm_(parameters: Any, max_norm: float, *args: Any, **kwargs: Any) -> th.Tensor:
        params = list(parameters)
        if params and params[0] is policy_params[0]:
            total = _flat_grad(params)
            reg = pending_reg.pop() if pending_reg else th.zeros_like(total)
            ppo = (total - reg)[actor_mask]
            reg = reg[actor_mask]
            per_update["reg_norm"].append(float(reg.norm()))
            per_update["ppo_norm"].append(float(ppo.norm()))
            denominator = float(reg.norm() * ppo.norm())
            per_update["cosine"].append(float(reg @ ppo) / denominator if denominator > 0 else math.nan)
        return original_clip(params, max_norm, *args, **kwargs)

    rows: list[dict[str, float]] = []
    snapshot: dict[str, th.Tensor] = {}

    from stable_baselines3.common.callbacks import BaseCallback

    class Recorder(BaseCallback):
        def _on_rollout_end(self) -> None:
            snapshot["psi"] = th.cat([p.detach().reshape(-1).clone() for p in disc_params])

        def _on_rollout_start(self) -> None:
            if "psi" not in snapshot:
                return
            values = model.logger.name_to_value
            after = th.cat([p.detach().reshape(-1) for p in disc_params])
            lr_disc = float(values.get("train/disc_learning_rate", math.nan))
            rows.append(
                {
                    "recipe": recipe,  # type: ignore[dict-item]
                    "seed": seed,
                    "update": len(rows) + 1,
                    "timesteps": model.num_timesteps,
                    "c": model.disc_lr_factor_value,
                    "disc_lr": lr_disc,
                    "disc_steps": model.disc_steps_per_update,
                    "predicted": lr_disc * model.disc_steps_per_update,
                    "path": float(np.sum(per_update["path"])),
                    "displacement": float((after - snapshot["psi"]).abs().mean()),
                    "heldout": float(values.get("train/divergence_heldout", math.nan)),
                    "active": float(values.get("train/disc_active_fraction", math.nan)),
                    "divergence": float(values.get("train/divergence", math.nan)),
                    "lambda": float(values.get("train/dice_lambda", math.nan)),
                    "approx_kl": float(values.get("train/approx_kl", math.nan)),
                    "ppo_grad": float(np.median(per_update["ppo_norm"])) if per_update["ppo_norm"] else math.nan,
                    "reg_grad": float(np.median(per_update["reg_norm"])) if per_update["reg_norm"] else 0.0,
                    "cosine": float(np.nanmedian(per_update["cosine"])) if per_update["cosine"] else math.nan,
                    "reg_kl_grad": float(np.median(per_update["kl_norm"])) if per_update["kl_norm"] else math.nan,
                    "reg_state_grad": float(np.median(per_update["state_norm"])) if per_update["state_norm"] else math.nan,
                    "std": float(values.get("train/std", math.nan)),
                }
            )
            for values_list in per_update.values():
                values_list.clear()

        def _on_step(self) -> bool:
            return len(rows) < updates

    th.nn.utils.clip_grad_norm_ = clip_grad_norm_  # type: ignore[assignment]
    try:
        import short_budget

        horizon = HORIZONS.get(recipe, short_budget.TIMESTEPS)
        if checkpoint is None:
            model.learn(max(horizon, (updates + 1) * model.n_steps * model.n_envs), callback=Recorder())
        else:  # the rest of the run's schedule, from where the checkpoint stopped
            remaining = max(horizon - model.num_timesteps, (updates + 1) * model.n_steps * model.n_envs)
            model.learn(remaining, callback=Recorder(), reset_num_timesteps=False)
    finally:
        th.nn.utils.clip_grad_norm_ = original_clip
    return rows[:updates]


def _chain_parts(row: dict[str, float]) -> str:
    """The chain rule's two gradient parts for the printed line (empty for the joint estimate)."""
    if math.isnan(row["reg_kl_grad"]):
        return ""
    return f" |gKL| {row['reg_kl_grad']:.3g} |gState| {row['reg_state_grad']:.3g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recipe", choices=(*RECIPES, "all"), default="all")
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PPO-DICE override (YAML value)")
    parser.add_argument("--out", default=None, help="append the rows to this CSV file")
    parser.add_argument("--checkpoint", default=None, help="start from this checkpoint folder of a run (one recipe, one seed)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = yaml.safe_load(value)
    recipes = RECIPES if args.recipe == "all" else (args.recipe,)
    all_rows = []
    for recipe in recipes:
        for seed in args.seeds:
            rows = probe(recipe, seed, args.updates, overrides, args.checkpoint)
            all_rows.extend(rows)
            for row in rows:
                print(
                    f"{recipe:<22} seed {seed} upd {row['update']:>3} c {row['c']:.4g} steps {row['disc_steps']:>5} "
                    f"pred {row['predicted']:.3g} path {row['path']:.3g} disp {row['displacement']:.3g} "
                    f"active {row['active']:.2f} heldout {row['heldout']:+.2e} D {row['divergence']:+.2e} "
                    f"lam {row['lambda']:.3g} |gPPO| {row['ppo_grad']:.3g} |gReg| {row['reg_grad']:.3g} "
                    f"cos {row['cosine']:+.2f} kl {row['approx_kl']:.3g}" + _chain_parts(row),
                    flush=True,
                )
    if args.out:
        path = Path(args.out)
        new = not path.exists()
        with path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=[*all_rows[0], "overrides"])
            if new:
                writer.writeheader()
            for row in all_rows:
                source = f"checkpoint={args.checkpoint}" if args.checkpoint else ""
                writer.writerow({**row, "overrides": ";".join(args.set) or source})
    return 0


if __name__ == "__main__":
    sys.exit(main())
