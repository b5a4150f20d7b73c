"""What a user reads of the rendering package (docstrings, help texts, shipped scene files, the
dashboard) cites only what an installed copy has: no repository documents or test files, and
papers by their short names."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FILES = sorted(
    [
        *(ROOT / "host" / "rendering").glob("*.py"),
        *(ROOT / "host" / "scenes").glob("*.toml"),
        ROOT / "host" / "dashboard.py",
    ]
)
#: a repository file a user of the installed package does not have, or an internal label
NOT_SHIPPED = re.compile(r"docs/|README|tests/|\.\./shared|\bseeds? ?-?0\d\d\b", re.IGNORECASE)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_reference_to_files_a_user_does_not_have(path):
    bad = [
        f"{path.name}:{n}: {line.strip()}"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if NOT_SHIPPED.search(line)
    ]
    assert not bad, "\n".join(bad)


def test_the_scan_sees_a_bad_reference():
    assert NOT_SHIPPED.search('(docs/design.md, "Scenes and rendering")')
    assert NOT_SHIPPED.search("Seed 000 virtual wall") and NOT_SHIPPED.search("the seed-000 wall")
    assert not NOT_SHIPPED.search("seed = 4  # of the random draws")
