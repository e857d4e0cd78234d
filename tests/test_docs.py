"""The docs/ pages the code cites: every ``docs/<page>.md#<anchor>`` reference in the package, the tests, the
README, the sweep configs and the docs themselves names a page that exists and a heading on it."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = re.compile(r"docs/([\w-]+\.md)(?:#([\w-]+))?")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    return {_anchor(m.group(1)) for m in re.finditer(r"^#+ (.+)$", page.read_text(), re.M)}


def _sources():
    for pattern in (
        "ttjax/**/*.py",
        "ttjax/**/*.xml",
        "ttjax/**/*.toml",
        "tests/**/*.py",
        "sweeps/*.toml",
        "docs/*.md",
    ):
        yield from ROOT.glob(pattern)
    yield ROOT / "README.md"


def test_cited_pages_and_anchors_exist():
    anchors = {p.name: _anchors(p) for p in (ROOT / "docs").glob("*.md")}
    missing = []
    count = 0
    for path in _sources():
        if path.name == "test_docs.py":
            continue
        for line_no, line in enumerate(path.read_text().splitlines(), 1):
            for page, anchor in REFERENCE.findall(line):
                count += 1
                if page not in anchors or (anchor and anchor not in anchors[page]):
                    missing.append(f"{path.relative_to(ROOT)}:{line_no}: docs/{page}#{anchor}")
    assert count > 30, "the code should cite its docs"
    assert not missing, "\n".join(missing)


def test_no_citation_of_files_outside_the_repository():
    outside = [
        str(p.relative_to(ROOT)) for p in _sources() if p.name != "test_docs.py" and "SCIENCE.md" in p.read_text()
    ]
    assert not outside, outside


def test_anchor_rule():
    assert _anchor("Ball guns") == "ball-guns"
    assert _anchor("Timing of a launch") == "timing-of-a-launch"
    assert _anchor("Hitting window and initial guess") == "hitting-window-and-initial-guess"
