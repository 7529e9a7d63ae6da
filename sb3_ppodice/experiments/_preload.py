"""
Imported once by the runner's fork server: the heavy imports (and torch's lazy ``torch._dynamo``) are paid once per
sweep, not per run. Nothing here starts threads or touches random state: each run is a fork of this process.
"""

import os

os.environ.update(dict.fromkeys(("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"), "1"))

import gymnasium  # noqa: F401
import stable_baselines3.common.env_util  # noqa: F401
import torch

import sb3_ppodice.experiments.integration
import sb3_ppodice.experiments.train  # noqa: F401

torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # imports torch._dynamo (about a second)
