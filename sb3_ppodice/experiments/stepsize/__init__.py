"""
The step-size study (policy-gradient step sizes and entropy collapse on the two-goal world).

:mod:`~sb3_ppodice.experiments.stepsize.batched` is its batched engine: thousands of independent agents
trained in lock-step as tensors, one step size, seed and optimiser state per agent (``kind: stepsize_batched``
sweep specs). The per-run SB3 version of the study (``kind: stepsize_study``) is
:mod:`sb3_ppodice.experiments.stepsize.study`.
"""
