"""
What the code and docs point to is in the repository: every file path they name exists (output folders a command
will create are not files it names), and no issue tracker numbers live in code, tests or docs (the history is in
git; references to other projects' GitHub issues stay).
"""

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TEXT_FILES = [
    *sorted((REPO / "sb3_ppodice").rglob("*.py")),
    *sorted((REPO / "sb3_ppodice").rglob("*.yml")),
    *sorted(path for path in (REPO / "tests").rglob("*.py") if path.name != Path(__file__).name),  # not its own examples
    *sorted((REPO / "benchmarks").glob("*.py")),
    *sorted((REPO / "devtools").rglob("*.py")),
    *sorted((REPO / "docs").glob("*.md")),
    REPO / "README.md",
    REPO / "BENCHMARKS.md",
]
#: A path into the repository's own folders, ending in a file name with an extension
PATH = re.compile(
    r"(?<![\w./-])((?:docs|benchmarks|devtools|tests|hyperparams|sweeps|examples|sb3_ppodice|\.ci)/[\w./-]*\w\.(?:md|py|yml|yaml|csv|png|json|txt|toml|cfg))\b"
)
#: An upper-case design note named without a folder (ALGORITHM.md, ECOSYSTEM.md, ...)
NOTE = re.compile(r"\b([A-Z][A-Z_]+\.md)\b")
ISSUE = re.compile(r"\b[Ii]ssues?[ -]#?\d+")


def _resolves(name: str, source: Path) -> bool:
    candidates = [REPO / name, source.parent / name, REPO / "sb3_ppodice" / name]
    return any(path.exists() for path in candidates) or any(REPO.glob(name))  # a glob pattern in a doc


def test_every_named_file_exists() -> None:
    missing = []
    for source in TEXT_FILES:
        for number, line in enumerate(source.read_text().splitlines(), 1):
            for name in PATH.findall(line):
                if "*" in name or "<" in name or re.search(r"--out\s+\S*" + re.escape(name), line):
                    continue
                if not _resolves(name, source):
                    missing.append(f"{source.relative_to(REPO)}:{number}: {name}")
            for note in NOTE.findall(line):
                if not (REPO / note).exists() and not (REPO / "docs" / note).exists():
                    missing.append(f"{source.relative_to(REPO)}:{number}: {note}")
    assert not missing, "\n".join(missing)


def test_no_issue_numbers() -> None:
    found = [
        f"{source.relative_to(REPO)}:{number}: {line.strip()[:100]}"
        for source in TEXT_FILES
        for number, line in enumerate(source.read_text().splitlines(), 1)
        if ISSUE.search(line) and "github.com" not in line and "GH issue" not in line
    ]
    assert not found, "\n".join(found)


#: A markdown link's target, ``[text](target)`` (not a web address or an anchor in the same page)
LINK = re.compile(r"\]\((?!https?://|mailto:|#)([^)\s]+)\)")


def test_every_markdown_link_resolves() -> None:
    broken, checked = [], 0
    for source in [path for path in TEXT_FILES if path.suffix == ".md"]:
        for number, line in enumerate(source.read_text().splitlines(), 1):
            for target in LINK.findall(line):
                checked += 1
                path = target.split("#", 1)[0]
                if path and not (source.parent / path).exists():
                    broken.append(f"{source.relative_to(REPO)}:{number}: {target}")
    assert checked > 20 and not broken, "\n".join(broken)


def test_the_link_check_finds_a_broken_link() -> None:
    assert LINK.findall("see [the doc](missing.md#part) and [SB3](https://example.org) and [here](#top)") == [
        "missing.md#part"
    ]
