"""
The generated blocks of the docs, rebuilt from committed run folders and panels; one module per page (or part of a
page), each runnable on its own, and all of them at once:

    python -m devtools.docs            # rewrite every generated block (and its figures)
    python -m devtools.docs --check    # exit 1 if a committed block differs from a regeneration (the tests run each)
"""

#: The modules, in the order ``python -m devtools.docs`` runs them
MODULES = (
    "defaults",
    "action_scale",
    "chain",
    "results",
    "hopper_lr",
    "stepsize",
    "stepsize_ppo",
    "stepsize_entropy",
    "cliff",
    "spec_keys",
)
