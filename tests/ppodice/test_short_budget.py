"""benchmarks/short_budget.py scores a model the same way every time (the identity envs draw their states from their
action space, which the score seeds), so its committed tables can be rerun."""

from experiments_helpers import load_script


def test_the_score_is_reproducible() -> None:
    module = load_script("short_budget")
    model = module.make_model("ppo", "identity_multibinary", 0)
    first, second = module.score(model, "identity_multibinary"), module.score(model, "identity_multibinary")
    assert first == second
