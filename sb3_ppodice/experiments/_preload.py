"""
Imported once by the runner's fork server (``multiprocessing`` forkserver preload): the heavy imports and
torch's lazy ``torch._dynamo`` import (triggered by the first optimizer) are paid once per sweep, not per run.
Nothing here creates threads or touches random state; each run is a fresh fork of this process.
"""

import os

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_name] = "1"

import gymnasium  # noqa: E402, F401
import stable_baselines3  # noqa: E402
import stable_baselines3.common.env_util  # noqa: E402, F401
import torch  # noqa: E402

import sb3_ppodice  # noqa: E402
import sb3_ppodice.experiments.integration  # noqa: E402
import sb3_ppodice.experiments.train  # noqa: E402, F401

torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # imports torch._dynamo (about a second)
