"""
Tables and figures of a ``stepsize_batched`` sweep, in the study's own form.

* **The optimum per panel.** Agents are sorted by step size and grouped in consecutive windows of ``w`` agents
  (``w = max(5, n // 16)``: 50 agents, about 0.75 decade, for the 800-agent grid). A window's score is its median
  iterations to threshold, a failure counting as never. The optimal window has the lowest score (ties: the higher
  success rate, then the lower mean iterations with a failure counted at the cap, then the smaller step size). The
  table gives its median step size, its success rate and those of the ``w`` agents just below and just above it.
  The *cliff* is the first window above the optimum whose success rate is below half the optimum's: the table
  gives its median step size and success rate (none when success never halves).
* **Figures** (one panel per subplot): iterations to threshold vs step size (log-log; failures at the cap in red,
  diverged runs in grey), final return vs step size, final entropy (normalised to the uniform policy) vs step
  size, and return / entropy over iterations for five agents around the optimum.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sb3_ppodice.experiments.document import Document
from sb3_ppodice.experiments.layout import read_json
from sb3_ppodice.stepsize.batched.optim import OPTIMIZERS
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.store import load_panels

__all__ = ["build_batched_report", "optimum_table", "window_size"]

_COLUMNS = [
    "panel",
    "agents",
    "success_rate",
    "optimal_step_size",
    "optimal_median_iterations",
    "success_at_optimum",
    "success_below",
    "success_above",
    "cliff_step_size",
    "success_past_cliff",
    "diverged",
    "frozen",
]


#: How the report names the engine's algorithms (a plan without ``algorithms`` predates PPO: REINFORCE)
ALGORITHM_NAMES = {"reinforce": "REINFORCE", "ppo": "PPO", "ppodice": "PPODICE"}


def window_size(n_agents: int) -> int:
    """:return: Agents per window of the optimum search"""
    return max(5, n_agents // 16)


def _window_rows(agents: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    ordered = agents.sort_values("step_size", kind="stable", ignore_index=True)
    return ordered, window_size(len(ordered))


def optimum_table(agents: pd.DataFrame) -> pd.DataFrame:
    """
    :param agents: The agents of one or more panels (``load_panels``)
    :return: One row per panel: see the module docstring
    """
    rows = []
    for panel, group in agents.groupby("panel", sort=True):
        ordered, w = _window_rows(group)
        iterations = np.where(ordered["success"], ordered["iterations"], np.inf)
        best = None
        for start in range(0, max(1, len(ordered) - w + 1)):
            part = slice(start, start + w)
            success = float(ordered["success"][part].mean())
            score = (float(np.median(iterations[part])), -success, float(ordered["iterations"][part].mean()), start)
            best = score if best is None or score < best else best
        assert best is not None
        start = int(best[3])
        window = ordered.iloc[start : start + w]
        success_rates = ordered["success"].astype(float).rolling(w).mean().to_numpy()[w - 1 :]  # window starting at i
        past = [i for i in range(start + 1, len(success_rates)) if success_rates[i] < 0.5 * success_rates[start]]
        cliff = ordered.iloc[past[0] : past[0] + w] if past and success_rates[start] > 0 else None
        below = ordered.iloc[max(0, start - w) : start]
        above = ordered.iloc[start + w : start + 2 * w]
        rows.append(
            {
                "panel": panel,
                "agents": len(ordered),
                "success_rate": float(ordered["success"].mean()),
                "optimal_step_size": float(window["step_size"].median()),
                "optimal_median_iterations": best[0],
                "success_at_optimum": float(window["success"].mean()),
                "success_below": float(below["success"].mean()) if len(below) else np.nan,
                "success_above": float(above["success"].mean()) if len(above) else np.nan,
                "cliff_step_size": float(cliff["step_size"].median()) if cliff is not None else np.nan,
                "success_past_cliff": float(cliff["success"].mean()) if cliff is not None else np.nan,
                "diverged": int(ordered["diverged"].sum()),
                "frozen": int((ordered["frozen_at"] > 0).sum()),
            }
        )
    return pd.DataFrame(rows, columns=_COLUMNS)


def _grid(panels: list[str]) -> tuple[plt.Figure, dict[str, plt.Axes]]:
    rows = sorted({p.rsplit("-", 1)[0] for p in panels})
    order = list(OPTIMIZERS)  # sgd, rmsprop, adam
    cols = sorted(
        {p.rsplit("-", 1)[1] for p in panels}, key=lambda name: (order.index(name) if name in order else len(order), name)
    )
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(3.4 * len(cols), 2.5 * len(rows)), squeeze=False, sharex=True)
    mapping = {}
    several_algorithms = len({row.split("-", 1)[0] for row in rows}) > 1  # else the title leaves the algorithm out
    for i, row in enumerate(rows):
        for j, col in enumerate(cols):
            ax = axes[i][j]
            if f"{row}-{col}" not in panels:  # a grid still running: no empty (and unscalable) log axes
                ax.set_axis_off()
                continue
            ax.set_title(f"{row if several_algorithms else row.split('-', 1)[1]} / {col}", fontsize=8)
            ax.tick_params(labelsize=7)
            mapping[f"{row}-{col}"] = ax
    return fig, mapping


def panel_max_entropy(panel: str) -> float:
    """:return: The largest entropy the policy of a panel (``<env>-<policy>-<approximator>-<optimizer>``) can have"""
    _, policy, approximator, _ = panel.split("-")
    return Policy(policy, approximator).max_entropy


def _scatter_figure(agents: pd.DataFrame, column: str, label: str, path: Path, log_y: bool = False) -> Path:
    fig, axes = _grid(sorted(agents["panel"].unique()))
    for panel, ax in axes.items():
        group = agents[agents["panel"] == panel]
        values = group[column] / (panel_max_entropy(panel) if column == "final_entropy" else 1.0)
        for mask, color, name in (
            (group["success"] & ~group["diverged"], "tab:blue", "success"),  # final return: a success may diverge later
            (~group["success"] & ~group["diverged"], "tab:red", "failure"),
            (group["diverged"], "0.6", "diverged"),
        ):
            ax.scatter(group["step_size"][mask], values[mask], s=4, c=color, label=name, linewidths=0)
        ax.set_xscale("log")
        if log_y:
            ax.set_yscale("log")
    first = next(iter(axes.values()))
    first.legend(fontsize=6, markerscale=2, loc="best")
    fig.supxlabel("step size", fontsize=9)
    fig.supylabel(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _curve_figure(agents: pd.DataFrame, curves: pd.DataFrame, optimum: pd.DataFrame, column: str, path: Path) -> Path:
    fig, axes = _grid(sorted(agents["panel"].unique()))
    factors = (0.1, 0.3, 1.0, 3.0, 10.0)
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(factors)))
    for panel, ax in axes.items():
        group = agents[agents["panel"] == panel]
        best = float(optimum.loc[optimum["panel"] == panel, "optimal_step_size"].iloc[0])
        scale = panel_max_entropy(panel) if column == "entropy" else 1.0
        for factor, color in zip(factors, colors, strict=True):
            agent = int(group.iloc[int(np.argmin(np.abs(np.log(group["step_size"] / (best * factor)))))]["agent"])
            trace = curves[(curves["panel"] == panel) & (curves["agent"] == agent)]
            step = float(group.loc[group["agent"] == agent, "step_size"].iloc[0])
            ax.plot(trace["iteration"], trace[column] / scale, color=color, lw=1, label=f"{step:.2g}")
        ax.set_xscale("log")
        ax.legend(fontsize=5, title="step size", title_fontsize=5, loc="best")
    fig.supxlabel("iteration", fontsize=9)
    fig.supylabel("mean return" if column == "return" else "entropy / max entropy", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_batched_report(out_dir: str | Path) -> tuple[Path, Path]:
    """
    Write ``report.md``, ``report.html``, ``tables/optimum.csv`` and ``figures/*.png`` for a sweep folder.

    :return: ``(report.md, report.html)``
    """
    out_dir = Path(out_dir)
    agents, curves, panels = load_panels(out_dir)
    plan = read_json(out_dir / "plan.json") or {}
    spec = plan.get("sweep", {})
    doc = Document()
    doc.heading(f"Step-size study (batched): {spec.get('name', out_dir.name)}", 1)
    final_mode = "final_return_last" in agents.columns and bool(agents["final_return_last"].notna().any())
    names = [ALGORITHM_NAMES.get(name, name) for name in spec.get("algorithms") or ["reinforce"]]
    if (spec.get("dice") or {}).get("divergence_estimator") == "chain":
        names = [f"{name} (the chain-rule estimate)" if name == "PPODICE" else name for name in names]
    algorithms = " and ".join(names)
    doc.text(
        f"{len(panels)} finished panels, {len(agents)} agents. {algorithms}, {spec.get('n_episodes')} episodes per"
        " iteration,"
        f" gamma = 1; an agent succeeds when mean - 3 sd / sqrt(n) of an iteration's returns reaches"
        f" {spec.get('threshold')}"
        + ("." if final_mode else f", and stops at {spec.get('max_iterations')} iterations otherwise.")
    )
    if final_mode:
        doc.text(
            "Final-return protocol: no agent stops early; every one runs all"
            f" {spec.get('max_iterations')} iterations, and its final return is the mean return of its last"
            f" {spec.get('final_episodes', 300)} episodes. Success and iterations are those of the first success, as in"
            " the early-stopping run of the same seeds."
        )
    if agents.empty:
        doc.text("No panel has finished yet.")
        figures: list[tuple[Path, str]] = []
        optimum = pd.DataFrame(columns=_COLUMNS)
    else:
        optimum = optimum_table(agents)
        doc.heading("The optimum per panel")
        doc.text(
            f"Windows of {window_size(int(optimum['agents'].max()))} consecutive agents by step size; the optimum is the"
            " window with the lowest median iterations to threshold (a failure counts as never)."
        )
        doc.table(optimum)
        doc.heading("Cost")
        doc.table(panels[["panel", "wall_s", "agent_steps", "agent_steps_fast_forwarded"]])
        figure_dir = out_dir / "figures"
        figure_dir.mkdir(exist_ok=True)
        figures = [
            (
                _scatter_figure(agents, "iterations", "iterations", figure_dir / "iterations.png", log_y=True),
                "Iterations to threshold vs step size (failures at the cap)",
            ),
            (
                _scatter_figure(agents, "final_return", "final mean return", figure_dir / "final_return.png"),
                "Final return vs step size",
            ),
            (
                _scatter_figure(agents, "final_entropy", "final entropy / max", figure_dir / "final_entropy.png"),
                "Final entropy (at the start state, normalised) vs step size",
            ),
            (
                _curve_figure(agents, curves, optimum, "return", figure_dir / "curves_return.png"),
                "Return over iterations, five agents around the optimum",
            ),
            (
                _curve_figure(agents, curves, optimum, "entropy", figure_dir / "curves_entropy.png"),
                "Entropy over iterations, five agents around the optimum",
            ),
        ]
        if final_mode:
            figures.insert(
                2,
                (
                    _scatter_figure(agents, "final_return_last", "final return", figure_dir / "final_return_last.png"),
                    f"Final return after {spec.get('max_iterations')} iterations (mean of the last"
                    f" {spec.get('final_episodes', 300)} episodes, no early stop) vs step size: the study's Figure 2,"
                    " bottom row",
                ),
            )
        doc.heading("Figures")
        for path, caption in figures:
            doc.figure(path, caption)
    tables = out_dir / "tables"
    tables.mkdir(exist_ok=True)
    optimum.to_csv(tables / "optimum.csv", index=False)
    markdown, html = out_dir / "report.md", out_dir / "report.html"
    markdown.write_text(doc.markdown(out_dir))
    html.write_text(doc.html(f"step-size study {spec.get('name', '')}"))
    return markdown, html
