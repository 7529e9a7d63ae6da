"""
Train one panel of the step-size study: ``N`` independent agents (one step size and one seed each) with the same
policy, approximator, optimiser and algorithm, in lock-step.

Each iteration every agent still in the batch runs ``E`` episodes; an agent succeeds at the first iteration whose
episode returns have a lower bound ``mean - 3 sd / sqrt(E)`` at or above the threshold, fails at the iteration cap
or when its parameters stop being finite, and then leaves the batch (the work shrinks as agents finish). The
update of the iteration follows its check, so a successful agent is never updated past its success.

A panel can hand its state to a callback after every iteration and be resumed from such a state
(:mod:`~sb3_ppodice.stepsize.batched.checkpoint`); the resumed panel ends with the same numbers as one that
ran through.
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch as th

from sb3_ppodice.stepsize.batched.checkpoint import PanelState
from sb3_ppodice.stepsize.batched.chain import regularizer_for
from sb3_ppodice.stepsize.batched.dice import DiceLog, DiceSettings, DiceState
from sb3_ppodice.stepsize.batched.entropy import record_trajectory_entropy
from sb3_ppodice.stepsize.batched.linear import Steps, collect_steps, linear_gradients
from sb3_ppodice.stepsize.batched.optim import RMSPROP_EPS, STUDY_RMSPROP_BETA, BatchedOptimizer
from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.ppo import PPOSettings, ppo_update
from sb3_ppodice.stepsize.batched.reinforce import reinforce_gradients
from sb3_ppodice.stepsize.batched.rollout import Episodes, collect, draw_noise
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld

__all__ = [
    "ALGORITHMS",
    "PanelConfig",
    "PanelResult",
    "agent_seeds",
    "init_agents",
    "lower_bound",
    "start_state",
    "train_panel",
]

ALGORITHMS = ("reinforce", "ppo", "ppodice")
#: The algorithms that update with :func:`~.ppo.ppo_update` after the check (and need a value function)
PPO_FAMILY = ("ppo", "ppodice")
#: PPODICE's curves, per iteration and agent: the numbers of the update that followed the iteration's check
DICE_CURVES = ("divergence", "dice_lambda", "divergence_heldout", "disc_active_fraction")
#: Optimisers that leave parameters unchanged at a zero gradient (Adam's momentum does not)
FROZEN_EXACT = ("sgd", "rmsprop")


@dataclass(frozen=True)
class PanelConfig:
    """
    :param policy: The policy family (parameterisation, approximator, baseline)
    :param optimizer: ``"sgd"``, ``"rmsprop"`` or ``"adam"``
    :param step_sizes: One step size per agent
    :param seeds: One seed per agent (parameters and episodes)
    :param algorithm: ``"reinforce"``, ``"ppo"`` (:mod:`~.ppo`; needs a policy with a baseline, its value function)
        or ``"ppodice"`` (PPO with :mod:`~.dice`'s regulariser; softmax policies)
    :param n_episodes: Episodes per iteration (``E``), >= 2
    :param threshold: Return threshold of the lower-bound rule
    :param max_iterations: Iteration cap
    :param vf_coef: Weight of the baseline's loss
    :param ppo: PPO's settings (``"ppo"`` and ``"ppodice"``)
    :param dice: PPODICE's settings (``"ppodice"`` only)
    :param stop_at_threshold: Stop an agent at its first success (the study's iterations-to-threshold runs); False
        runs every agent to the cap (the study's final-return runs): ``success`` and ``iterations`` then still record
        the first success, which is the early-stopping run's (the same seeds give the same iterations up to it)
    :param final_episodes: The final return is the mean return of the last ``final_episodes`` episodes
        (``ceil(final_episodes / n_episodes)`` iterations), recorded as ``final_return_last`` when
        ``stop_at_threshold`` is False
    :param rmsprop_beta: RMSprop's rate in ``v <- v + beta (g^2 - v)`` (the study's 0.05; torch's default is 0.01)
    :param rmsprop_eps: RMSprop's ``eps``
    :param fast_forward: End a frozen agent's run at once (a deterministic softmax policy under SGD or RMSprop, whose
        every later iteration would repeat the last one exactly); False simulates those iterations too
    """

    policy: Policy
    optimizer: str
    step_sizes: tuple[float, ...]
    seeds: tuple[int, ...]
    algorithm: str = "reinforce"
    n_episodes: int = 50
    threshold: float = 5.0
    max_iterations: int = 2000
    vf_coef: float = 0.5
    stop_at_threshold: bool = True
    final_episodes: int = 300
    rmsprop_beta: float = STUDY_RMSPROP_BETA
    rmsprop_eps: float = RMSPROP_EPS
    fast_forward: bool = True
    ppo: PPOSettings = field(default_factory=PPOSettings)
    dice: DiceSettings = field(default_factory=DiceSettings)

    def __post_init__(self) -> None:
        if len(self.step_sizes) != len(self.seeds):
            raise ValueError(f"{len(self.step_sizes)} step sizes but {len(self.seeds)} seeds: need one of each per agent")
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm {self.algorithm!r} is not supported: use one of {ALGORITHMS}")
        if self.n_episodes < 2:
            raise ValueError(f"n_episodes={self.n_episodes} must be >= 2 (the lower bound needs a standard deviation)")
        if self.algorithm in PPO_FAMILY and not self.policy.baseline:
            raise ValueError(f"algorithm {self.algorithm!r} needs a value function: build the Policy with baseline=True")
        if self.algorithm == "ppodice" and not self.policy.discrete:
            raise ValueError("algorithm 'ppodice' is implemented for the softmax policy only")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations={self.max_iterations} must be >= 1")
        if self.final_episodes < 1:
            raise ValueError(f"final_episodes={self.final_episodes} must be >= 1")

    @property
    def final_iterations(self) -> int:
        """The iterations whose returns make the final return: ``ceil(final_episodes / n_episodes)``, at most the cap"""
        return min(self.max_iterations, -(-self.final_episodes // self.n_episodes))


@dataclass
class PanelResult:
    """
    :param agents: One row per agent: ``step_size, seed, success, diverged, iterations, final_return,
        final_entropy, final_far_fraction``, and for the softmax ``final_entropy_trajectory`` (the entropy averaged
        over every step of the last iteration's episodes, the study's form; ``final_entropy`` is the start state's;
        NaN for an agent that diverged)
    :param curves: Per iteration and agent: ``(max_iterations, N)`` arrays ``return``, ``entropy``,
        ``far_fraction`` (NaN after the agent left), and for PPODICE :data:`DICE_CURVES` (the update after the
        iteration's check; NaN where the agent was not updated)
    :param wall_s: Wall time of the panel (over every segment; the work lost after a segment's last checkpoint is
        not counted)
    :param agent_steps: Environment steps taken by all agents together
    :param agent_steps_skipped: Steps of the fast-forwarded iterations of frozen agents (not simulated)
    :param iterations_run: The last iteration any agent ran
    :param resumed_at: The iterations after which the panel was resumed from a checkpoint, in order
    :param shards: Into how many shards its agents were split (:mod:`~.shards`; ``wall_s`` is then the longest
        shard's)
    """

    agents: dict[str, np.ndarray]
    curves: dict[str, np.ndarray]
    wall_s: float
    agent_steps: int
    agent_steps_skipped: int = 0
    iterations_run: int = 0
    log: list[str] = field(default_factory=list)
    resumed_at: tuple[int, ...] = ()
    shards: int = 1


def agent_seeds(panel_seed: int, n_agents: int) -> tuple[int, ...]:
    """
    :return: ``n_agents`` seeds from ``numpy.random.SeedSequence(panel_seed)``; agent ``i``'s seed depends on
        ``panel_seed`` and ``i`` only, so a longer list starts with the shorter one
    """
    return tuple(int(child.generate_state(1)[0]) for child in np.random.SeedSequence(panel_seed).spawn(n_agents))


def init_agents(policy: Policy, seeds: tuple[int, ...]) -> tuple[Params, list[th.Generator]]:
    """:return: The stacked initial parameters and each agent's generator (advanced past its initialisation)"""
    generators = [th.Generator().manual_seed(seed) for seed in seeds]
    per_agent = [policy.init(generator) for generator in generators]
    params = {key: th.stack([agent[key] for agent in per_agent]) for key in per_agent[0]}
    return params, generators


def lower_bound(returns: th.Tensor) -> th.Tensor:
    """:return: ``mean - 3 sd / sqrt(n)`` per row of ``returns`` ``(N, n)`` (sample sd, ``ddof=1``)"""
    return returns.mean(dim=1) - 3.0 * returns.std(dim=1, correction=1) / math.sqrt(returns.shape[1])


def _iterate(
    config: PanelConfig, world: TwoGoalWorld, params: Params, noise: th.Tensor
) -> tuple[Episodes, Params | None, th.Tensor, Steps | None]:
    """
    :return: One iteration's episodes, each agent's REINFORCE gradient (None for PPO, which updates after the
        check), which agents acted deterministically (softmax), and the linear fast path's steps (else None)
    """
    policy = config.policy
    if config.algorithm == "reinforce" and policy.approximator == "linear":
        steps = collect_steps(policy, world, params, noise)
        deterministic = steps.deterministic(noise.shape[0]) if policy.discrete else th.zeros(noise.shape[0], dtype=th.bool)
        return steps.episodes, linear_gradients(policy, params, steps, config.vf_coef), deterministic, steps
    episodes = collect(policy, world, params, noise)
    assert episodes.deterministic is not None
    grads = reinforce_gradients(policy, params, episodes, config.vf_coef) if config.algorithm == "reinforce" else None
    return episodes, grads, episodes.deterministic, None


def _subset(
    keep: th.Tensor, ids: th.Tensor, generators: list[th.Generator], params: Params, grads: Params | None
) -> tuple[th.Tensor, list[th.Generator], Params, Params | None]:
    if keep.all():
        return ids, generators, params, grads
    rows = keep.nonzero().squeeze(1)
    return (
        ids[rows],
        [generators[i] for i in rows.tolist()],
        {key: value[rows] for key, value in params.items()},
        None if grads is None else {key: value[rows] for key, value in grads.items()},
    )


def _finite(params: Params) -> th.Tensor:
    flags = [th.isfinite(value).flatten(1).all(dim=1) for value in params.values()]
    return th.stack(flags).all(dim=0)


def _check_resume(config: PanelConfig, resume: PanelState) -> None:
    agents = resume.agents
    if not (
        len(agents.get("seed", ())) == len(config.seeds)
        and np.array_equal(agents["seed"], np.asarray(config.seeds, dtype=np.int64))
        and np.array_equal(agents["step_size"], np.asarray(config.step_sizes, dtype=np.float64))
        and resume.optimizer.name == config.optimizer
        and (
            config.optimizer != "rmsprop"  # only RMSprop reads them (and only its panel hashes cover them)
            or (resume.optimizer.rmsprop_beta, resume.optimizer.rmsprop_eps) == (config.rmsprop_beta, config.rmsprop_eps)
        )
        and ("final_return_last" in agents) == (not config.stop_at_threshold)
        and all(values.shape[0] == config.max_iterations for values in resume.curves.values())
        and 0 <= resume.iteration < config.max_iterations
        and len(resume.generator_states) == len(resume.ids)
        and (resume.dice is not None) == (config.algorithm == "ppodice")
        and (resume.dice is None or len(resume.dice.lam) == len(resume.ids))
    ):
        raise ValueError(
            f"the state to resume (iteration {resume.iteration}, optimizer {resume.optimizer.name!r},"
            f" {len(agents.get('seed', ()))} agents, {len(resume.ids)} training with {len(resume.generator_states)}"
            f" generator states) is not one of this panel ({config.optimizer!r}, {len(config.seeds)} agents,"
            f" {config.max_iterations} iterations): its seeds, step sizes, settings or generator states differ"
        )


def train_panel(
    config: PanelConfig,
    progress: Callable[[str], None] | None = None,
    every: int = 100,
    resume: PanelState | None = None,
    checkpoint: Callable[[PanelState], None] | None = None,
) -> PanelResult:
    """
    Train every agent of the panel to success, the iteration cap or divergence.

    :param progress: Called with a one-line status every ``every`` iterations
    :param resume: A state taken by ``checkpoint`` from a run of the same panel, or :func:`start_state`'s, or a
        part of either (:func:`~sb3_ppodice.stepsize.batched.shards.split_state`): go on from there (the
        state is consumed: its tensors and arrays are updated in place)
    :param checkpoint: Called after every iteration that leaves agents training, with the panel's state (live
        tensors: save or copy them before the next iteration, e.g. with
        :func:`~sb3_ppodice.stepsize.batched.checkpoint.save_state`)
    :raises ValueError: If ``resume`` is not a state of this panel
    """
    if resume is None:
        state, generators = _start(config)
    else:
        _check_resume(config, resume)
        state, generators = resume, resume.generators()
        if state.iteration > 0:  # a state before the first iteration starts the panel: nothing is resumed
            state.resumed_at = (*state.resumed_at, state.iteration)
        if not config.stop_at_threshold:  # a state saved before final returns were taken as agents left
            _fill_final_returns(config, state)
    return _train(config, state, generators, progress, every, checkpoint)


def start_state(config: PanelConfig) -> PanelState:
    """:return: The panel's state before its first iteration, generator states included (``train_panel(config,
    resume=start_state(config))`` equals ``train_panel(config)``)"""
    state, generators = _start(config)
    state.generator_states = [generator.get_state() for generator in generators]
    return state


def _start(config: PanelConfig) -> tuple[PanelState, list[th.Generator]]:
    """:return: A panel's state before its first iteration, and the agents' generators"""
    n_total = len(config.seeds)
    params, generators = init_agents(config.policy, config.seeds)
    step_sizes = th.as_tensor(config.step_sizes, dtype=th.float64)
    optimizer = BatchedOptimizer(config.optimizer, step_sizes, params, config.rmsprop_beta, config.rmsprop_eps)
    agents = {
        "step_size": np.asarray(config.step_sizes, dtype=np.float64),
        "seed": np.asarray(config.seeds, dtype=np.int64),
        "success": np.zeros(n_total, dtype=bool),
        "diverged": np.zeros(n_total, dtype=bool),
        "iterations": np.zeros(n_total, dtype=np.int64),
        "final_return": np.full(n_total, np.nan),
        "final_entropy": np.full(n_total, np.nan),
        "final_far_fraction": np.full(n_total, np.nan),
        "frozen_at": np.zeros(n_total, dtype=np.int64),
    }
    if not config.stop_at_threshold:
        agents["final_return_last"] = np.full(n_total, np.nan)
    if config.policy.discrete:
        agents["final_entropy_trajectory"] = np.full(n_total, np.nan)
    names = ("return", "entropy", "far_fraction") + (DICE_CURVES if config.algorithm == "ppodice" else ())
    curves = {name: np.full((config.max_iterations, n_total), np.nan, dtype=np.float32) for name in names}
    dice = DiceState.start(config.policy, config.dice, config.seeds) if config.algorithm == "ppodice" else None
    state = PanelState(0, th.arange(n_total), params, optimizer, [], agents, curves, 0, 0, 0.0, dice=dice)
    return state, generators


def _final_returns(config: PanelConfig, returns: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """:return: The mean return of the last ``final_iterations`` iterations of the agents ``columns`` (complete curves)"""
    return returns[config.max_iterations - config.final_iterations :, columns].astype(np.float64).mean(axis=0)


def _fill_final_returns(config: PanelConfig, state: PanelState) -> None:
    """The final return of each agent that has left (not diverged) and has none yet, from its complete curve."""
    final = state.agents["final_return_last"]
    left = np.setdiff1d(np.arange(len(final)), state.ids.numpy())
    todo = left[np.isnan(final[left]) & ~state.agents["diverged"][left]]
    if len(todo):
        final[todo] = _final_returns(config, state.curves["return"], todo)


def _record_first_success(agents: dict[str, np.ndarray], columns: np.ndarray, success: th.Tensor, iteration: int) -> th.Tensor:
    """Record the agents ``columns`` that succeed for the first time now; :return: no success (nobody leaves for it)"""
    first = (success & ~th.as_tensor(agents["success"][columns])).numpy()
    agents["success"][columns[first]] = True
    agents["iterations"][columns[first]] = iteration
    return th.zeros_like(success)


def _record_leaving(
    config: PanelConfig,
    agents: dict[str, np.ndarray],
    gone: np.ndarray,
    success: th.Tensor,
    iteration: int,
    last: dict[str, th.Tensor],
    leaving: th.Tensor,
    returns: np.ndarray,
) -> None:
    """
    The rows of the agents ``gone`` (ids) that leave the batch now: outcome, iterations, their last numbers, and
    (no early stop) the final return from their curve of ``returns``, complete by now (run or fast-forwarded to the
    cap).
    """
    if config.stop_at_threshold:
        agents["success"][gone] = success.numpy()
        agents["iterations"][gone] = th.where(success, iteration, config.max_iterations).numpy()
    else:  # the first success was recorded when it happened
        agents["iterations"][gone[~agents["success"][gone]]] = config.max_iterations
        agents["final_return_last"][gone] = _final_returns(config, returns, gone)
    for key, values in last.items():
        agents[key][gone] = values[leaving].numpy()


def _keep(optimizer: BatchedOptimizer, dice: DiceState | None, keep: th.Tensor) -> None:
    """Keep the optimiser state (and the discriminators) of the agents ``keep`` (a mask) only"""
    rows = keep.nonzero().squeeze(1)
    optimizer.keep(rows)
    if dice is not None:
        dice.keep(rows)


def _ppo_family_update(
    config: PanelConfig,
    dice: DiceState | None,
    params: Params,
    optimizer: BatchedOptimizer,
    episodes: Episodes,
    generators: list[th.Generator],
) -> DiceLog | None:
    """PPO's update of every agent, with PPODICE's regulariser when ``dice`` is given; :return: its numbers"""
    regularizer = None
    if dice is not None:
        regularizer = regularizer_for(config.policy, dice, config.dice, config.ppo.n_epochs, config.ppo.batch_size)
    return ppo_update(config.policy, params, optimizer, episodes, generators, config.ppo, regularizer=regularizer)


def _record_dice(curves: dict[str, np.ndarray], iteration: int, columns: np.ndarray, log: DiceLog) -> None:
    """PPODICE's numbers of the update after iteration ``iteration``'s check, for the agents ``columns``"""
    values = {
        "divergence": log.divergence,
        "dice_lambda": log.lam,
        "divergence_heldout": log.heldout,
        "disc_active_fraction": log.active,
    }
    for name, value in values.items():
        curves[name][iteration - 1, columns] = value.numpy()


def _train(
    config: PanelConfig,
    state: PanelState,
    generators: list[th.Generator],
    progress: Callable[[str], None] | None,
    every: int,
    checkpoint: Callable[[PanelState], None] | None,
) -> PanelResult:
    """The iterations after the first ``state.iteration`` ones."""
    started = time.perf_counter() - state.wall_s
    policy, world = config.policy, TwoGoalWorld(discrete=config.policy.discrete)
    start_obs = world.reset((1,)).to(th.float32)
    n_total = len(config.seeds)
    params, optimizer, ids, agents, curves = state.params, state.optimizer, state.ids, state.agents, state.curves
    agent_steps, agent_steps_skipped = state.agent_steps, state.agent_steps_skipped
    iteration = done = state.iteration
    frozen_ok = config.fast_forward and config.optimizer in FROZEN_EXACT and policy.discrete
    for iteration in range(done + 1, config.max_iterations + 1):
        noise = draw_noise(policy, generators, config.n_episodes, world.max_steps)
        episodes, grads, deterministic, steps = _iterate(config, world, params, noise)
        lengths = episodes.lengths.sum(dim=1)
        agent_steps += int(lengths.sum())
        returns = episodes.returns
        mean_return = returns.mean(dim=1)
        entropy = policy.entropy(params, start_obs.expand(len(ids), 2))
        far_fraction = episodes.far.to(th.float64).mean(dim=1)
        columns = ids.numpy()
        curves["return"][iteration - 1, columns] = mean_return.numpy()
        curves["entropy"][iteration - 1, columns] = entropy.numpy()
        curves["far_fraction"][iteration - 1, columns] = far_fraction.numpy()
        success = lower_bound(returns) >= config.threshold
        if not config.stop_at_threshold:  # record the first success; the agent trains on to the cap
            success = _record_first_success(agents, columns, success, iteration)
        # A deterministic softmax policy has a zero gradient; SGD and RMSprop then leave it unchanged, so every
        # later iteration repeats this one: the agent's outcome at the cap is known now (exact fast-forward).
        frozen = deterministic & ~success & frozen_ok
        leaving = success | frozen | th.tensor(iteration == config.max_iterations)
        if frozen.any():
            gone = ids[frozen].numpy()
            agents["frozen_at"][gone] = iteration
            for name, values in (("return", mean_return), ("entropy", entropy), ("far_fraction", far_fraction)):
                curves[name][iteration:, gone] = values[frozen].numpy()
            skipped = (config.max_iterations - iteration) * lengths[frozen].sum()
            agent_steps_skipped += int(skipped)
        if leaving.any():
            last = {"final_return": mean_return, "final_entropy": entropy, "final_far_fraction": far_fraction}
            gone = ids[leaving].numpy()
            record_trajectory_entropy(policy, agents, gone, params, episodes, leaving, steps)
            _record_leaving(config, agents, gone, success[leaving], iteration, last, leaving, curves["return"])
        stay = ~leaving
        if not stay.all():
            _keep(optimizer, state.dice, stay)
            if grads is None:
                episodes = episodes.select(stay.nonzero().squeeze(1))
        ids, generators, params, grads = _subset(stay, ids, generators, params, grads)
        if len(ids) == 0:
            break
        if grads is None:
            log = _ppo_family_update(config, state.dice, params, optimizer, episodes, generators)
            if log is not None:
                _record_dice(curves, iteration, ids.numpy(), log)
        else:
            optimizer.step(params, grads)
        finite = _finite(params)
        if not finite.all():
            broken = ids[~finite].numpy()
            agents["diverged"][broken] = True
            # the iteration of a first success stays (no early stop: the agent trained on after it, then diverged)
            agents["iterations"][broken[~agents["success"][broken]]] = iteration
            agents["final_return"][broken] = curves["return"][iteration - 1, broken]
            agents["final_entropy"][broken] = curves["entropy"][iteration - 1, broken]
            agents["final_far_fraction"][broken] = curves["far_fraction"][iteration - 1, broken]
            _keep(optimizer, state.dice, finite)
            ids, generators, params, grads = _subset(finite, ids, generators, params, grads)
            if len(ids) == 0:
                break
        if checkpoint is not None:
            states = [generator.get_state() for generator in generators]
            elapsed = time.perf_counter() - started
            checkpoint(
                PanelState(
                    iteration,
                    ids,
                    params,
                    optimizer,
                    states,
                    agents,
                    curves,
                    agent_steps,
                    agent_steps_skipped,
                    elapsed,
                    state.resumed_at,
                    state.dice,
                )
            )
        if progress is not None and iteration % every == 0:
            progress(f"iteration {iteration}: {len(ids)}/{n_total} agents training, {time.perf_counter() - started:.0f} s")
    wall_s = time.perf_counter() - started
    return PanelResult(agents, curves, wall_s, agent_steps, agent_steps_skipped, iteration, resumed_at=state.resumed_at)
