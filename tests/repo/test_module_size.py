"""Small modules: no file of the package over 500 lines, and the algorithm readable in one folder of about 3.5k."""

from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "sb3_ppodice"
MAX_LINES = 500
MAX_ALGORITHM_LINES = 3_500


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def test_no_module_is_over_500_lines() -> None:
    sizes = {str(path.relative_to(PACKAGE)): _lines(path) for path in PACKAGE.rglob("*.py")}
    assert len(sizes) > 50
    assert {name: n for name, n in sizes.items() if n > MAX_LINES} == {}


def test_the_algorithm_is_one_folder_of_at_most_about_3500_lines() -> None:
    total = sum(_lines(path) for path in (PACKAGE / "ppodice").glob("*.py"))
    assert 1_000 < total <= MAX_ALGORITHM_LINES
