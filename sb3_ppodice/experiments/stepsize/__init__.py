"""
The step-size study (policy-gradient step sizes and entropy collapse on the two-goal world): per run on the SB3
harness (:mod:`~sb3_ppodice.experiments.stepsize.study`, ``kind: stepsize_study``), or thousands of agents trained
in lock-step as tensors (:mod:`~sb3_ppodice.experiments.stepsize.batched`, ``kind: stepsize_batched``).
"""
