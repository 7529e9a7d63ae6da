"""
:class:`DiscriminatorTrainer`: the discriminator's steps, its divergence estimate, its health and the recycling of its
dormant units.

For MLP discriminators on a parameter-free features extractor (the common case: flat observations, or the policy's
features; ReLU, Tanh, LeakyReLU or ELU) it uses a hand-written forward and backward pass on one stacked batch, which
avoids autograd's per-op overhead; ``tests/ppodice/test_discriminator.py`` checks its gradients against autograd.
Every other configuration takes the autograd path.
"""

from collections.abc import Sequence

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_ppodice.common.adam import adam_update_, bias_corrections
from sb3_ppodice.ppodice.discriminator import DiscBatch, DiscEstimate, DiscHealth, Discriminator
from sb3_ppodice.ppodice.divergences import divergence_estimate, divergence_with_grads, effective_share

#: A unit counts as active on a row when the derivative of its activation there is above this
ACTIVE_THRESHOLD = 1e-4


def _activate_(activation_fn: type[nn.Module], z: th.Tensor) -> th.Tensor:
    """The activation in place, for the classes of the fast path at their default arguments."""
    if issubclass(activation_fn, nn.ReLU):
        return z.relu_()
    if issubclass(activation_fn, nn.Tanh):
        return z.tanh_()
    if issubclass(activation_fn, nn.LeakyReLU):
        return nn.functional.leaky_relu_(z)
    return nn.functional.elu_(z)


def _activation_grad(activation_fn: type[nn.Module], h: th.Tensor, grad: th.Tensor) -> th.Tensor:
    """
    Gradient through the activation, from its output ``h``: ReLU ``h > 0``; Tanh ``1 - h^2``; LeakyReLU
    ``1`` or its slope 0.01; ELU (alpha 1) ``1`` or ``h + 1``.
    """
    if issubclass(activation_fn, nn.ReLU):
        return th.ops.aten.threshold_backward(grad, h, 0.0)
    if issubclass(activation_fn, nn.Tanh):
        return grad * (1.0 - h * h)
    if issubclass(activation_fn, nn.LeakyReLU):
        return th.where(h > 0, grad, 0.01 * grad)
    return th.where(h > 0, grad, grad * (h + 1.0))


def decay_(params: Sequence[th.Tensor], optimizer: th.optim.Adam, weight_decay: float) -> None:
    """Decoupled weight decay, ``p <- (1 - lr * weight_decay) p`` before the Adam step (``torch.optim.AdamW``)."""
    if weight_decay > 0:
        factor = 1.0 - optimizer.param_groups[0]["lr"] * weight_decay
        with th.no_grad():
            for p in params:
                p.mul_(factor)


def adam_step_(param: th.Tensor, grad: th.Tensor, optimizer: th.optim.Adam) -> None:
    """
    One Adam update of ``param`` in place, with the state and hyperparameters of ``optimizer``.

    Same update as ``torch.optim.Adam`` (no weight decay, no amsgrad) and the same state layout
    (``step``, ``exp_avg``, ``exp_avg_sq``), so the optimizer's ``state_dict()`` saves and restores it;
    it only skips the per-call overhead of ``Optimizer.step()`` (about 60 us on one tensor).

    :param param: The (flat) parameter tensor the optimizer was built on
    :param grad: Its gradient
    :param optimizer: An Adam optimizer holding ``param`` in its single param group
    """
    group = optimizer.param_groups[0]
    state = optimizer.state[param]
    if len(state) == 0:
        state["step"] = th.zeros((), dtype=th.float32)
        state["exp_avg"] = th.zeros_like(param, memory_format=th.preserve_format)
        state["exp_avg_sq"] = th.zeros_like(param, memory_format=th.preserve_format)
    state["step"] += 1
    correction1, correction2_sqrt = bias_corrections(float(state["step"]), group["betas"])
    rate = group["lr"] / correction1
    adam_update_(param.data, grad, state["exp_avg"], state["exp_avg_sq"], rate, correction2_sqrt, group["betas"], group["eps"])


class DiscriminatorTrainer:
    """
    Takes discriminator steps on ``-D_hat + ortho_coef * penalty`` and evaluates ``D_hat`` with its
    gradients for the policy regulariser.

    On the fast path the MLP's weights are re-bound as views of one flat tensor, so gradient clipping
    and Adam are a handful of tensor ops; the optimizer is then built on that flat tensor (its
    ``state_dict`` is a normal Adam state). Do not move the discriminator to another device afterwards.

    :param discriminator: The network (already on its device)
    :param learning_rate: Initial learning rate (the caller updates it per update)
    :param divergence: ``"kl"`` or ``"chi2"``
    :param gamma: Discount factor
    :param ortho_coef: Weight of the orthogonality penalty
    :param max_grad_norm: Gradient-norm clip for the discriminator
    :param use_fast_path: Use the hand-written pass when the discriminator supports it
    :param optimizer_kwargs: Extra Adam arguments (default: the authors' ``eps=1e-5``)
    :param weight_decay: Decoupled weight decay (as ``torch.optim.AdamW``; the optimizer stays an ``Adam``)
    :param output_penalty: ``alpha`` of the penalty ``alpha * mean(g^2)`` on the outputs of the step's batch (all
        three blocks), added to ``-D`` in the steps only: the estimate and the policy's term are ``D``'s
    """

    def __init__(
        self,
        discriminator: Discriminator,
        learning_rate: float,
        divergence: str,
        gamma: float,
        ortho_coef: float,
        max_grad_norm: float,
        use_fast_path: bool = True,
        optimizer_kwargs: dict | None = None,
        weight_decay: float = 0.0,
        output_penalty: float = 0.0,
    ) -> None:
        self.disc = discriminator
        self.output_penalty = output_penalty
        self.divergence = divergence
        self.gamma = gamma
        self.ortho_coef = ortho_coef
        self.max_grad_norm = max_grad_norm
        self.weight_decay = weight_decay
        self.fast = use_fast_path and discriminator.supports_fast_path
        optimizer_kwargs = {"eps": 1e-5, **(optimizer_kwargs or {})}
        if self.fast:
            self.flat, self.flat_grad = self._flatten_parameters()
            self._weight_grads = [self._view_of(self.flat_grad, lin.weight) for lin in discriminator.linears]
            self._bias_grads = [self._view_of(self.flat_grad, lin.bias) for lin in discriminator.linears]
            self.optimizer: th.optim.Adam = th.optim.Adam([self.flat], lr=learning_rate, **optimizer_kwargs)
        else:
            self.optimizer = th.optim.Adam(discriminator.parameters(), lr=learning_rate, **optimizer_kwargs)
        self.params = list(discriminator.parameters())
        self._inputs_of: DiscBatch | None = None
        self._inputs = th.empty(0)

    def _flatten_parameters(self) -> tuple[nn.Parameter, th.Tensor]:
        params = [p for lin in self.disc.linears for p in (lin.weight, lin.bias)]
        flat = nn.Parameter(th.cat([p.detach().reshape(-1) for p in params]))
        self._offsets: dict[int, int] = {}
        offset = 0
        for p in params:
            self._offsets[id(p)] = offset
            p.data = flat.data[offset : offset + p.numel()].view_as(p)
            offset += p.numel()
        return flat, th.zeros_like(flat.data)

    def _view_of(self, flat: th.Tensor, p: th.Tensor) -> th.Tensor:
        offset = self._offsets[id(p)]
        return flat[offset : offset + p.numel()].view_as(p)

    def set_learning_rate(self, learning_rate: float) -> None:
        """:param learning_rate: The discriminator's learning rate from now on"""
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate

    # ----- shared pieces -------------------------------------------------------------------------
    @staticmethod
    def _split(g: th.Tensor, n0: int, n: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        return g[:n0], g[n0 : n0 + n], g[n0 + n :]

    def _output_grads(
        self, g: th.Tensor, n0: int, n: int, next_weight: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """
        The estimate, dD/dg on the stacked outputs and, with ``next_weight``, dD/dw on the s' block (the residual is
        then ``g(s) - gamma * w * g(s')``).
        """
        g0, g_s, g_next = self._split(g, n0, n)
        if next_weight is None:
            grads = divergence_with_grads(self.divergence, g0, g_s, g_next, self.gamma)
            return grads.estimate, th.cat([grads.d_g0, grads.d_g, grads.d_g_next]), None
        grads = divergence_with_grads(self.divergence, g0, g_s, next_weight * g_next, self.gamma)
        return grads.estimate, th.cat([grads.d_g0, grads.d_g, grads.d_g_next * next_weight]), grads.d_g_next * g_next

    def _blocks(self, g: th.Tensor, batch: DiscBatch) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The stacked outputs split into ``g0``, ``g`` and ``g_next``, the s' block weighted when the batch says so."""
        g0, g_s, g_next = self._split(g, batch.n0, batch.n)
        if batch.next_weight is not None:
            g_next = batch.next_weight * g_next
        return g0, g_s, g_next

    def _batch_estimate(self, g: th.Tensor, batch: DiscBatch) -> th.Tensor:
        """``D_hat`` from the stacked outputs, with autograd (the s' block weighted when the batch says so)."""
        return divergence_estimate(self.divergence, *self._blocks(g, batch), self.gamma)

    # ----- the hand-written pass -----------------------------------------------------------------
    def _fast_inputs(self, batch: DiscBatch) -> th.Tensor:
        # train_steps() then estimate() on the same batch: build the (parameter-free) inputs once
        if self._inputs_of is batch:
            return self._inputs
        with th.no_grad():
            features = self.disc.extract(batch.obs)
        self._inputs_of, self._inputs = batch, features if self.disc.q_head else th.cat([features, batch.rep], dim=1)
        return self._inputs

    def _fast_forward(self, x: th.Tensor) -> list[th.Tensor]:
        """Activations ``[x, h_1, ..., h_L, out]`` of the MLP."""
        acts = [x]
        last = len(self.disc.linears) - 1
        for i, lin in enumerate(self.disc.linears):
            z = th.addmm(lin.bias, acts[-1], lin.weight.T)
            if i < last:
                z = _activate_(self.disc.activation_fn, z)
            acts.append(z)
        return acts

    def _fast_outputs(self, acts: list[th.Tensor], rep: th.Tensor) -> th.Tensor:
        out = acts[-1]
        return (out * rep).sum(dim=1) if self.disc.q_head else out.squeeze(1)

    def _fast_backward(self, acts: list[th.Tensor], d_out: th.Tensor, into_grads: bool) -> th.Tensor | None:
        """
        Back-propagate ``d_out`` (gradient w.r.t. the MLP output).

        :param into_grads: Write the weight gradients into the flat gradient buffer (and return nothing);
            otherwise return the gradient w.r.t. the input's action columns.
        """
        delta = d_out
        linears = self.disc.linears
        for i in range(len(linears) - 1, -1, -1):
            if into_grads:
                th.mm(delta.T, acts[i], out=self._weight_grads[i])
                th.sum(delta, dim=0, out=self._bias_grads[i])
                if i == 0:
                    return None
            if i == 0:
                # only the action columns of the input matter to the regulariser
                return delta @ linears[0].weight[:, linears[0].in_features - self.disc.rep_dim :]
            d_prev = delta @ linears[i].weight
            delta = _activation_grad(self.disc.activation_fn, acts[i], d_prev)
        return None

    def _fast_step(self, x: th.Tensor, batch: DiscBatch) -> th.Tensor:
        rep = batch.rep
        with th.no_grad():
            acts = self._fast_forward(x)
            g = self._fast_outputs(acts, rep)
            estimate, d_g, _ = self._output_grads(g, batch.n0, batch.n, batch.next_weight)
            d_loss_dg = -d_g  # we minimise -D
            if self.output_penalty > 0:  # + alpha * mean(g^2)
                d_loss_dg = d_loss_dg + (2.0 * self.output_penalty / g.numel()) * g
            d_out = d_loss_dg[:, None] * rep if self.disc.q_head else d_loss_dg[:, None]
            self._fast_backward(acts, d_out, into_grads=True)
            if self.ortho_coef > 0:
                # d/dW sum ||W W^T o (1 - I)||_F^2 = 4 (W W^T o (1 - I)) W
                for lin, d_w in zip(self.disc.linears, self._weight_grads):
                    if lin.out_features > 1:
                        gram = lin.weight @ lin.weight.T
                        gram.diagonal().zero_()
                        d_w.addmm_(gram, lin.weight, alpha=4.0 * self.ortho_coef)
            # clip_grad_norm_ semantics: scale by max_norm / (norm + 1e-6) when that is below 1
            norm = th.linalg.vector_norm(self.flat_grad)
            self.flat_grad.mul_(th.clamp(self.max_grad_norm / (norm + 1e-6), max=1.0))
            decay_([self.flat], self.optimizer, self.weight_decay)
            adam_step_(self.flat, self.flat_grad, self.optimizer)
        return -estimate

    # ----- the autograd pass ---------------------------------------------------------------------
    def _autograd_step(self, batch: DiscBatch) -> th.Tensor:
        g = self.disc(batch.obs, batch.rep)
        loss = -self._batch_estimate(g, batch)
        total = loss + self.ortho_coef * self.disc.orthogonality_penalty() if self.ortho_coef > 0 else loss
        if self.output_penalty > 0:
            total = total + self.output_penalty * g.pow(2).mean()
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        th.nn.utils.clip_grad_norm_(self.params, self.max_grad_norm)
        decay_(self.params, self.optimizer, self.weight_decay)
        self.optimizer.step()
        return loss.detach()

    # ----- public API ----------------------------------------------------------------------------
    def train_steps(self, batch: DiscBatch, n_steps: int) -> float:
        """
        Take ``n_steps`` optimiser steps on the same batch (paper Algorithm 1, inner loop).

        :return: The last step's loss ``-D_hat`` (before that step's update; no orthogonality term)
        """
        loss = th.zeros(())
        if self.fast:
            x = self._fast_inputs(batch)
            for _ in range(n_steps):
                loss = self._fast_step(x, batch)
        else:
            for _ in range(n_steps):
                loss = self._autograd_step(batch)
        return float(loss)

    def outputs(self, obs: PyTorchObs, rep: th.Tensor) -> th.Tensor:
        """
        ``g(s, a)`` at the current ``psi``, without gradients (e.g. at the redrawn actions of the swap baseline).

        :param obs: Observations
        :param rep: Action representations
        :return: Shape ``(n,)``
        """
        with th.no_grad():
            if not self.fast:
                return self.disc(obs, rep)
            features = self.disc.extract(obs)
            x = features if self.disc.q_head else th.cat([features, rep], dim=1)
            return self._fast_outputs(self._fast_forward(x), rep)

    def health(self, batch: DiscBatch) -> DiscHealth:
        """
        Diagnose the discriminator on ``batch``: the estimate, and which hidden units are alive.

        A hidden unit is active when the derivative of its activation exceeds :data:`ACTIVE_THRESHOLD` on at
        least one row (ReLU: a positive output; Tanh: not saturated). Takes no step and draws no noise.

        :param batch: Typically a fresh rollout before any step on it, where ``theta = theta_old`` and the true
            divergence is 0
        """
        with th.no_grad():
            features = self.disc.extract(batch.obs)
            x = features if self.disc.q_head else th.cat([features, batch.rep], dim=1)
            # rows that all read the same input (a rollout that stays in one state, for a state-only discriminator)
            # give the same g whatever the weights: that says nothing about the discriminator. Read on the raw rows,
            # so that a features extractor that maps different rows to one point still counts as constant
            observations = batch.obs.values() if isinstance(batch.obs, dict) else [batch.obs]
            varied = any(bool((rows != rows[:1]).any()) for rows in (*observations, batch.rep))
            active, total, dead_layers = 0, 0, 0
            scores: list[th.Tensor] = []
            for module in self.disc.net:
                if isinstance(module, nn.Linear):
                    x = module(x)
                    continue
                with th.enable_grad():
                    z = x.detach().requires_grad_(True)
                    h = module(z)
                    (slope,) = th.autograd.grad(h.sum(), z)
                alive = (slope.abs() > ACTIVE_THRESHOLD).any(dim=0)
                active += int(alive.sum())
                total += alive.numel()
                dead_layers += int(not bool(alive.any()))
                mean_slope = slope.abs().mean(dim=0)
                scores.append(mean_slope / mean_slope.mean().clamp_min(1e-12))
                x = h.detach()
            g = (x * batch.rep).sum(dim=1) if self.disc.q_head else x.squeeze(1)
            grads = divergence_with_grads(self.divergence, *self._blocks(g, batch), self.gamma)
            estimate, ess = grads.estimate, effective_share(grads.d_g)
        # constant up to rounding: identical rows can differ in the last bit through the matmul's blocking
        spread = float(g.max() - g.min())
        constant = varied and spread <= 1e-6 * (1.0 + float(g.abs().max()))
        fraction = active / total if total else float("nan")  # a linear discriminator has no hidden units
        return DiscHealth(float(estimate), fraction, dead_layers, constant, tuple(scores), ess)

    def recycle_(self, unit_scores: Sequence[th.Tensor], threshold: float, generator: th.Generator) -> int:
        """
        Recycle the dormant hidden units, as ReDo does (Sokar et al., ICML 2023): a unit whose score (its mean
        activation slope on a batch over its layer's mean, from :meth:`health`) is at most ``threshold`` gets fresh
        incoming weights (rows of a new orthogonal matrix with the initial gain), a zero bias and zero outgoing
        weights, so that the network's output does not change; the Adam moments of those weights are reset.

        ReDo scores a unit by its mean activation; scoring by the activation's derivative instead makes a
        saturated Tanh unit dormant too, and for ReLU it is the fraction of rows on which the unit is active.

        :param unit_scores: One score tensor per hidden layer, as in :attr:`DiscHealth.unit_scores`
        :param threshold: Units with a score ``<= threshold`` are recycled
        :param generator: The noise for the new weights
        :return: The number of units recycled
        """
        recycled = 0
        linears = self.disc.linears
        with th.no_grad():
            for layer, scores in enumerate(unit_scores):
                dormant = th.nonzero(scores <= threshold).flatten()
                if dormant.numel() == 0:
                    continue
                incoming, outgoing = linears[layer], linears[layer + 1]
                fresh = th.empty_like(incoming.weight)
                nn.init.orthogonal_(fresh, gain=float(np.sqrt(2)), generator=generator)
                incoming.weight[dormant] = fresh[dormant]
                incoming.bias[dormant] = 0.0
                outgoing.weight[:, dormant] = 0.0
                for moment in self._adam_moments(incoming.weight):
                    moment[dormant] = 0.0
                for moment in self._adam_moments(incoming.bias):
                    moment[dormant] = 0.0
                for moment in self._adam_moments(outgoing.weight):
                    moment[:, dormant] = 0.0
                recycled += int(dormant.numel())
        return recycled

    def _adam_moments(self, param: th.Tensor) -> list[th.Tensor]:
        """Adam's first and second moments of ``param`` (views into the flat state on the fast path; none before a step)."""
        state = self.optimizer.state.get(self.flat if self.fast else param, {})
        moments = [state[key] for key in ("exp_avg", "exp_avg_sq") if key in state]
        return [self._view_of(m, param) for m in moments] if self.fast else moments

    def estimate(self, batch: DiscBatch, need_rep_grad: bool) -> DiscEstimate:
        """
        ``D_hat`` at the current ``psi`` and, if asked, ``dD/drep`` on every row; ``dD/dw`` on the s' block when the
        batch has ``next_weight``.

        :param batch: The batch (``rep`` detached)
        :param need_rep_grad: Whether to compute the gradient with respect to the action representation
        """
        if self.fast:
            with th.no_grad():
                x = self._fast_inputs(batch)
                acts = self._fast_forward(x)
                g = self._fast_outputs(acts, batch.rep)
                estimate, d_g, d_w = self._output_grads(g, batch.n0, batch.n, batch.next_weight)
                d_rep = None
                if need_rep_grad:
                    if self.disc.q_head:
                        d_rep = d_g[:, None] * acts[-1]
                    else:
                        d_rep = self._fast_backward(acts, d_g[:, None], into_grads=False)
            return DiscEstimate(estimate, g, d_rep, d_w)
        rep = batch.rep.detach().requires_grad_(need_rep_grad)
        with th.enable_grad() if need_rep_grad else th.no_grad():
            g = self.disc(batch.obs, rep)
            estimate, d_g, d_w = self._output_grads(g, batch.n0, batch.n, batch.next_weight)
            d_rep = th.autograd.grad(g, rep, grad_outputs=d_g.detach())[0] if need_rep_grad else None
        return DiscEstimate(estimate.detach(), g.detach(), d_rep, None if d_w is None else d_w.detach())
