"""
The step-size study's batched engine: ``N`` independent agents trained in lock-step as tensors.

* :mod:`.world`: the two-goal dynamics and the tile coding, vectorised (exactly the gym envs' and the wrapper's);
* :mod:`.policies`: softmax / squashed-Gaussian policies, linear on tiles or 2 x 32 ReLU, batched parameters;
* :mod:`.optim`: SGD, RMSprop and Adam with one step size per agent;
* :mod:`.rollout`, :mod:`.linear`: episodes (dense, or as a flat list of steps for linear policies);
* :mod:`.reinforce`, :mod:`.ppo`: the updates, as SB3's REINFORCE / PPO compute them for one agent;
* :mod:`.dice`: PPODICE's regulariser as hooks of the PPO update (a discriminator per agent);
* :mod:`.exact`: the exact distributions of the discrete world (the reference for the divergence estimate);
* :mod:`.engine`: one panel (stopping rule, shrinking batch, exact fast-forward of frozen agents);
* :mod:`.checkpoint`, :mod:`.shards`: a panel's state saved and resumed, and split into shards;
* :mod:`.spec`, :mod:`.store`, :mod:`.plan`, :mod:`.run`, :mod:`.report`: ``kind: stepsize_batched`` specs, panel
  folders, the dry run, the CLI, the report.
"""
