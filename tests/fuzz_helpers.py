"""The bad values of every class, per parameter PPODICE adds (the constructor's and the sweep spec's fuzz tests)."""

import torch as th

NAN, INF = float("nan"), float("inf")
#: Per parameter, the bad values of each class (all must be refused)
BAD: dict[str, list[object]] = {
    "divergence": ["js", "", None, 1, ["kl"], "KL"],
    "dice_lambda": [-1.0, NAN, INF, -INF, True, "max", None, [0.1], "0.1"],
    "lambda_quantile": [0.0, -0.5, 1.5, NAN, INF, True, "0.9", None],
    "n_disc_steps": [0, -3, 2.5, True, NAN, "5", None],
    "disc_lr_factor": [0.0, -1.0, NAN, INF, True, "fast", None, [1.0]],
    "disc_lr_schedule": ["linear", "", None, 1, ["follow"]],
    "disc_net_arch": [[64, -1], [64, 0], [64, True], [64, 2.5], "64", 64, {"pi": [64]}],
    "disc_activation_fn": ["relu", "torch.nn.ReLU", th.nn.ReLU(), 1, None, th.optim.Adam],
    "disc_ortho_coef": [-1e-4, NAN, INF, True, "1e-4", None],
    "disc_max_grad_norm": [0.0, -0.5, NAN, INF, True, None, "0.5"],
    "disc_weight_decay": [-0.1, NAN, INF, True, None, "0"],
    "disc_output_penalty": [-0.01, NAN, INF, True, None, "0"],
    "initial_states": ["reset", "", None, 0],
    "disc_features_extractor_class": ["NatureCNN", th.nn.ReLU(), 3],
    "disc_features_extractor_kwargs": ["features_dim=512", [("features_dim", 512)], 3],
    "initial_states_capacity": [0, -1, 2.5, True, NAN, "10", None],
    "target_divergence": [0.0, -0.1, NAN, INF, True, "0.1", None],
    "disc_recycle_threshold": [-0.1, 1.0, 2.0, NAN, INF, True, "off"],
    "gamma": [1.0, 1.5, -0.1, NAN, INF, True, "0.99"],
    "disc_input": ["features", "", None, 1, ["observation"]],
    "disc_action_scale": ["std", "", None, 1.0, True, ["policy_std"]],
    "disc_gamma": [1.0, 1.5, -0.1, NAN, INF, True, "0.99"],
    "disc_fan_in_reference": [0, -64, 64.5, NAN, INF, True, "64"],
    "divergence_estimator": ["chain_rule", "", None, 1, True, ["chain"]],
}
