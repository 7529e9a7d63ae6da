"""benchmarks/estimate_anatomy.py: the estimate taken apart on a batch built by hand, with the termination rows known."""

import math

import numpy as np
import pytest
import torch as th

from benchmarks.estimate_anatomy import anatomy
from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import DiscBatch


def test_anatomy_by_hand() -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, seed=0, device="cpu")
    n = 6
    gen = th.Generator().manual_seed(0)
    batch = DiscBatch(th.randn(3 * n, 3, generator=gen), th.randn(3 * n, 1, generator=gen), n, n)
    g = model.disc_trainer.outputs(batch.obs, batch.rep).double()
    g0, g_s, g_next = g[:n], g[n : 2 * n], g[2 * n :]
    # rows 1 and 4 end an episode; row 4 at a time limit, so only row 1 is a termination (its s' is a reset state)
    starts = np.array([1, 0, 1, 0, 0, 1], dtype=np.float32)
    out = anatomy(model, batch, starts, truncated={4})
    gamma = model.gamma
    r = [float(g_s[i] - gamma * g_next[i]) for i in range(n)]
    weights = [math.exp(x) / sum(math.exp(y) for y in r) for x in r]
    lme = math.log(sum(math.exp(x) for x in r) / n)
    lme_without = math.log(sum(math.exp(x) for i, x in enumerate(r) if i != 1) / (n - 1))
    head = (1 - gamma) * float(g0.mean())
    assert out["terminations"] == 1
    assert out["estimate"] == pytest.approx(head - lme, rel=1e-5, abs=1e-7)
    assert out["estimate_without_terminations"] == pytest.approx(head - lme_without, rel=1e-5, abs=1e-7)
    assert out["termination_weight"] == pytest.approx(weights[1], rel=1e-5)
    assert out["largest_weight"] == pytest.approx(max(weights), rel=1e-5)
    assert out["ess"] == pytest.approx(1 / sum(w * w for w in weights) / n, rel=1e-5)
    assert out["g_reset_minus_median"] == pytest.approx(float(g_next[1] - g_s.median()), rel=1e-5, abs=1e-7)
