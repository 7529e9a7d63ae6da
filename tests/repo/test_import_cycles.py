"""No import cycle in sb3_ppodice (function-level imports count), and the checker finds one when there is one."""

from pathlib import Path

from devtools import import_cycles

REPO = Path(__file__).resolve().parents[2]


def _checker():
    return import_cycles


def test_no_import_cycle_in_the_package() -> None:
    checker = _checker()
    edges = checker.graph()
    assert "sb3_ppodice.experiments.spec" in edges and len(edges) > 40
    assert checker.cycles(edges) == []


def test_no_private_name_crosses_modules() -> None:
    assert _checker().private_imports() == []


def _planted(tmp_path: Path, monkeypatch, modules: dict[str, str]):
    """The checker pointed at a throw-away ``sb3_ppodice`` package made of ``modules`` (name -> source)."""
    checker = _checker()
    package = tmp_path / "sb3_ppodice"
    package.mkdir()
    for name, source in {"__init__": "", **modules}.items():
        (package / f"{name}.py").write_text(source)
    monkeypatch.setattr(checker, "ROOT", package)
    return checker


def test_the_checker_finds_private_imports(tmp_path: Path, monkeypatch) -> None:
    checker = _planted(
        tmp_path,
        monkeypatch,
        {
            "a": "def _helper():\n    pass\n",
            "b": "from sb3_ppodice.a import _helper\nfrom sb3_ppodice import a\na._helper()\n",
        },
    )
    assert checker.private_imports() == ["sb3_ppodice.b: a._helper", "sb3_ppodice.b: from sb3_ppodice.a import _helper"]


def test_the_checker_finds_a_cycle_through_a_function_level_import(tmp_path: Path, monkeypatch) -> None:
    modules = {
        "a": "from sb3_ppodice import b\n",
        "b": "def f():\n    from sb3_ppodice.c import g\n",
        "c": "import sb3_ppodice.a\n",
        "d": "from . import a\n",
    }
    checker = _planted(tmp_path, monkeypatch, modules)
    assert checker.cycles(checker.graph()) == [["sb3_ppodice.a", "sb3_ppodice.b", "sb3_ppodice.c"]]
    assert checker.main() == 1


#: room -> the rooms it may import (the top-level ``sb3_ppodice`` package registers the study's envs with gymnasium)
ROOMS = {
    "sb3_ppodice.ppodice": {"sb3_ppodice.ppodice", "sb3_ppodice.common"},
    "sb3_ppodice.common": {"sb3_ppodice.common"},
    "sb3_ppodice.experiments": {"sb3_ppodice.experiments", "sb3_ppodice.common", "sb3_ppodice.ppodice"},
    "sb3_ppodice.stepsize": {"sb3_ppodice.stepsize", "sb3_ppodice.experiments", "sb3_ppodice.common", "sb3_ppodice.ppodice"},
}


def _room(module: str) -> str | None:
    return next((room for room in ROOMS if module == room or module.startswith(room + ".")), None)


def _crossings(edges: dict[str, set[str]]) -> list[tuple[str, str]]:
    return sorted(
        (module, target)
        for module, targets in edges.items()
        if (room := _room(module)) is not None
        for target in targets
        if (other := _room(target)) is not None and other not in ROOMS[room]
    )


def test_each_room_imports_only_the_rooms_below_it() -> None:
    """The algorithm never imports the harness or the study; the harness never imports the study (entry points)."""
    edges = _checker().graph()
    assert {_room(module) for module in edges} >= set(ROOMS)
    assert _crossings(edges) == []


def test_the_room_check_can_fail() -> None:
    edges = {"sb3_ppodice.ppodice.ppodice": {"sb3_ppodice.experiments.config.files"}, "sb3_ppodice.experiments.plan": set()}
    assert _crossings(edges) == [("sb3_ppodice.ppodice.ppodice", "sb3_ppodice.experiments.config.files")]
