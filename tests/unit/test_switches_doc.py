"""docs/switches.md lists every ``WARPDEM_*`` environment variable the package names, and no other.

The names are collected from the text of the package's Python files under ``warpdem/`` (comments and docstrings
included: a switch named only there is documented too), so a new switch fails the first test until it has a row
and a removed one fails the second until its row goes.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "switches.md"
NAME = re.compile(r"WARPDEM_[A-Z0-9_]+")


def _source_names() -> set[str]:
    """Every ``WARPDEM_*`` name in the package's Python source."""
    names: set[str] = set()
    for path in sorted((ROOT / "warpdem").rglob("*.py")):
        names.update(NAME.findall(path.read_text(encoding="utf-8")))
    return names


def _doc_text() -> str:
    return DOC.read_text(encoding="utf-8")


def _table_names() -> set[str]:
    """The ``WARPDEM_*`` names in the doc's table rows (lines that start with ``|``)."""
    rows = [line for line in _doc_text().splitlines() if line.lstrip().startswith("|")]
    return {name for row in rows for name in NAME.findall(row)}


def test_every_switch_in_the_source_is_documented():
    """Each ``WARPDEM_*`` name in warpdem/'s Python files has a row in docs/switches.md's table."""
    source = _source_names()
    assert source, "no WARPDEM_* name found under warpdem/: the test is looking in the wrong place"
    missing = sorted(source - _table_names())
    assert not missing, f"docs/switches.md has no table row for: {', '.join(missing)}"


def test_every_documented_switch_exists_in_the_source():
    """Each ``WARPDEM_*`` name in docs/switches.md's table is still named in warpdem/'s Python files."""
    documented = _table_names()
    assert documented, "docs/switches.md's table names no WARPDEM_* variable"
    stale = sorted(documented - _source_names())
    assert not stale, f"docs/switches.md's table lists names the package no longer has: {', '.join(stale)}"
