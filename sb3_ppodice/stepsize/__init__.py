"""
The step-size study (policy-gradient step sizes and entropy collapse on the two-goal world), a plug-in of the
harness: its envs (:mod:`~sb3_ppodice.stepsize.envs`), its policy (:mod:`~sb3_ppodice.stepsize.policies`),
REINFORCE (:mod:`~sb3_ppodice.stepsize.reinforce`), and two ways to run it: per run on the SB3 harness
(:mod:`~sb3_ppodice.stepsize.study`, ``kind: stepsize_study``), or thousands of agents trained in lock-step as
tensors (:mod:`~sb3_ppodice.stepsize.batched`, ``kind: stepsize_batched``). Both kinds reach the harness through
the entry points declared in ``setup.cfg`` (:mod:`sb3_ppodice.experiments.kinds`).
"""
