"""
Imported once by the runner's fork server: the heavy imports (and torch's lazy ``torch._dynamo``) are paid once per
sweep, not per run. Nothing here starts threads or touches random state: each run is a fork of this process.

In the fork server itself it also sets ``PR_SET_PDEATHSIG``: the fork server is killed with the runner, even by
SIGKILL, and each run, whose parent-death signal is tied to the fork server, dies with it at once, before it can
write another file. The signal follows the *thread* that started the fork server: the runner starts its runs (and so
the fork server) from its main thread; a program that started them from a worker thread would lose its fork server
when that thread ends. (A runner that died before the ``prctl`` call leaves the fork server to exit on its own, when
its pipe from the runner closes.)
"""

import contextlib
import ctypes
import os
import signal
import sys

if sys.platform.startswith("linux") and sys.argv[:1] == ["-c"] and "multiprocessing.forkserver" in sys.modules:
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG

os.environ.update(dict.fromkeys(("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"), "1"))

import gymnasium  # noqa: F401
import stable_baselines3.common.env_util  # noqa: F401
import torch

import sb3_ppodice.experiments.integration
import sb3_ppodice.experiments.train  # noqa: F401

torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # imports torch._dynamo (about a second)
