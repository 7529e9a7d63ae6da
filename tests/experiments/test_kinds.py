"""The plug-in kinds implement their protocols: every hook is there, with the protocol's parameters."""

import inspect

import pytest

from sb3_ppodice.experiments import kinds


def _hooks(protocol: type) -> dict[str, list[str]]:
    return {
        name: list(inspect.signature(member).parameters)[1:]
        for name, member in vars(protocol).items()
        if inspect.isfunction(member) and not name.startswith("_")
    }


@pytest.mark.parametrize(
    "kind, finder, protocol",
    [
        *((kind, kinds.study, kinds.StudyKind) for kind in kinds.study_kinds()),
        *((kind, kinds.engine, kinds.EngineKind) for kind in kinds.engine_kinds()),
    ],
)
def test_kind_implements_protocol(kind, finder, protocol):
    module = finder(kind)
    assert module is not None
    hooks = _hooks(protocol)
    assert hooks, protocol
    assert isinstance(module.SCHEMA, type) and "model_fields" in dir(module.SCHEMA), kind
    for name, parameters in hooks.items():
        hook = getattr(module, name, None)
        assert callable(hook), f"{kind}: {name} missing"
        assert list(inspect.signature(hook).parameters) == parameters, (kind, name)


def test_unknown_kinds_are_none():
    assert kinds.study("sweep") is None and kinds.study(None) is None and kinds.study(["x"]) is None
    assert kinds.engine("stepsize_study") is None and kinds.engine(3) is None


def test_a_plugin_without_a_hook_is_refused_by_name(monkeypatch):
    module = kinds.study("stepsize_study")
    monkeypatch.delattr(module, "study_plan_lines")
    with pytest.raises(TypeError, match=r"stepsize_study.*study_plan_lines"):
        kinds.study("stepsize_study")


def test_signature_check_can_fail(monkeypatch):
    module = kinds.study("stepsize_study")
    monkeypatch.setattr(module, "study_plan_lines", lambda sweep: [])
    with pytest.raises(AssertionError, match="study_plan_lines"):
        test_kind_implements_protocol("stepsize_study", kinds.study, kinds.StudyKind)


def test_the_kinds_are_entry_points_of_this_package():
    """The harness holds no table of kinds: the step-size study's two come from the package's metadata."""
    assert kinds.study_kinds() == ("stepsize_study",) and kinds.engine_kinds() == ("stepsize_batched",)
