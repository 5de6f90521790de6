"""tools/bench_model.py runs and writes the documented JSON (timings themselves are not asserted)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

TOOL = Path(__file__).resolve().parents[2] / "tools" / "bench_model.py"


def test_bench_tool_smoke(tmp_path: Path, capsys) -> None:
    spec = importlib.util.spec_from_file_location("bench_model", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "bench.json"
    mod.main(["--n", "2000", "--repeat", "1", "--scalar-calls", "50", "--json", str(out)])
    data = json.loads(out.read_text())
    for key in ("vector_cases_per_s", "scalar_us_row1", "scalar_us_sweep", "vector_status_counts", "machine"):
        assert key in data
    assert sum(data["vector_status_counts"]) == 2000
    assert data["vector_status_counts"][0] == 2000  # the physical sweep has no failures
    assert "cases/s" in capsys.readouterr().out
