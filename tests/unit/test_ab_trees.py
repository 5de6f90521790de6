"""tools/ab_trees.py, the interleaved bench of several source trees (issue 8, session 17: it found the
regression of change 46). What it must get right: each run imports the tree it names, not the checkout."""

from __future__ import annotations

import json
import pathlib
import subprocess

import pytest

from tests.unit.tools_module import load_tool

_BENCH = ["--device", "cpu", "--dim", "2", "--n", "200", "--steps", "5"]


def _tool(ab: pathlib.Path):
    mod = load_tool("ab_trees")
    mod.AB = ab  # (a temporary folder, not the checkout's _ab/)
    return mod


def test_runs_each_tree_interleaved_and_imports_its_own_code(tmp_path):
    tool = _tool(tmp_path / "_ab")
    tool.prepare(["HEAD"])
    init = tmp_path / "_ab" / "HEAD" / "warpdem" / "__init__.py"
    assert init.is_file()
    out = tmp_path / "ab.json"
    assert tool.main(["run", "--rounds", "1", "--json", str(out), "--", *_BENCH]) == 0
    rep = json.loads(out.read_text())
    assert [r["tree"] for r in rep["runs"]] == ["HEAD", "this"]  # every tree, in turn
    assert {r["tree"] for r in rep["summary"]} == {"HEAD", "this"}
    assert all(r["median"] > 0 for r in rep["summary"])
    assert [r["over_this"] for r in rep["summary"] if r["tree"] == "this"] == [1.0]
    # a prepared tree's own package is the one imported: a probe in its __init__ stops its run only
    init.write_text(init.read_text() + "\nimport os\nif os.environ.get('AB_PROBE'):\n    raise SystemExit('probe')\n")
    with pytest.raises(SystemExit, match="the bench failed in .*HEAD"):
        tool.main(["run", "--rounds", "1", "--env", "AB_PROBE=1", "--", *_BENCH])


def test_refuses_bad_input(tmp_path):
    tool = _tool(tmp_path / "_ab")
    with pytest.raises(SystemExit, match="no prepared tree"):
        tool.main(["run", "--", *_BENCH])
    tool.prepare(["HEAD"])
    with pytest.raises(SystemExit, match="exists"):
        tool.prepare(["HEAD"])
    with pytest.raises(SystemExit, match="NAME=VALUE"):
        tool.main(["run", "--env", "X", "--", *_BENCH])
    with pytest.raises(SystemExit, match="rounds"):
        tool.main(["run", "--rounds", "0", "--", *_BENCH])
    with pytest.raises(SystemExit, match="git archive"):
        tool.prepare(["no-such-commit-xyz"])
    with pytest.raises(SystemExit, match=r"--trees nope: not prepared \(have: HEAD\)"):
        tool.main(["run", "--trees", "nope", "--", *_BENCH])


def test_trees_picks_the_prepared_trees_it_names(tmp_path):
    tool = _tool(tmp_path / "_ab")
    sha = subprocess.run(["git", "-C", str(tool.ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                         check=True).stdout.strip()
    tool.prepare(["HEAD", sha])  # two trees (of one commit, which any clone has, shallow or not)
    out = tmp_path / "ab.json"
    assert tool.main(["run", "--rounds", "1", "--trees", sha, "--json", str(out), "--", *_BENCH]) == 0
    assert [r["tree"] for r in json.loads(out.read_text())["runs"]] == [sha, "this"]  # not HEAD
