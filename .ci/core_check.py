"""Run by .ci/run in a venv holding only the core install: PPODICE trains, saves, loads and predicts the same."""

import sys
import tempfile
from pathlib import Path

import numpy as np
import torch as th

from sb3_ppodice import PPODICE

th.set_num_threads(1)
harness = [name for name in ("scipy", "pandas", "pyarrow", "matplotlib", "pydantic", "tabulate") if name in sys.modules]
model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=128, batch_size=64, n_epochs=2, seed=0).learn(256)
with tempfile.TemporaryDirectory() as folder:
    path = Path(folder) / "model.zip"
    model.save(path)
    loaded = PPODICE.load(path)
    obs = np.zeros((4, 4), dtype=np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.set_env(model.get_env())
    loaded.learn(128)
if harness:
    sys.exit(f"core install: the algorithm imported harness packages {harness}")
print("core install: PPODICE trains, saves, loads and predicts without the experiments extra")
