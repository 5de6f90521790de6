"""``output.energy_books = false``: a run without the dissipation books (issue 8: leave out what a scene does
not ask for). The books only record where energy went; they feed nothing back, so on the CPU the run is the same
to the bit: the same crossings and the same kinetic energy at every series row. What goes is the balance:
results.json's energy block says why it is missing, and series.csv has no energy_total_J (without the books the
diagnostics' total leaves the dissipated energy out and is no balance)."""

from __future__ import annotations

import csv
import json

import pytest

from warpdem.config import ConfigError, load_config
from warpdem.run import run

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _run(tmp_path, books: str):
    out = tmp_path / f"books_{books}"
    cfg = load_config("configs/hopper2d_ci.toml", [
        f'output.dir="{out}"', "run.discharge_max_s=0.3", "output.quiet=true", f"output.energy_books={books}",
        'numerics.device="cpu"',  # (CUDA's packed scatter pass adds by float atomics: not the same to the bit)
        # (the same pass either way: "auto" would take the lane pass for the run without books, whose force sums
        # are in another order; tests/integration/test_lanes_run.py)
        'numerics.force_pass="scatter"',
    ])
    assert cfg.output.energy_books is (books == "true")
    run(cfg)
    with open(out / "series.csv") as fh:
        series = list(csv.DictReader(fh))
    return out, series, json.loads((out / "results.json").read_text())


def test_the_run_without_books_is_the_same_run(tmp_path):
    on_dir, on_series, on = _run(tmp_path, "true")
    off_dir, off_series, off = _run(tmp_path, "false")
    assert on["flow"]["events"] == off["flow"]["events"] > 0
    assert (on_dir / "crossings.csv").read_bytes() == (off_dir / "crossings.csv").read_bytes()
    assert [r["kinetic_energy_J"] for r in on_series] == [r["kinetic_energy_J"] for r in off_series]
    assert "energy_total_J" in on_series[0] and "energy_total_J" not in off_series[0]
    assert on["energy"]["dissipated_J"] > 0
    assert set(off["energy"]) == {"reason"} and "output.energy_books = false" in off["energy"]["reason"]


def test_energy_books_must_be_a_boolean():
    with pytest.raises(ConfigError, match="energy_books") as e:
        load_config("configs/hopper2d_ci.toml", ['output.energy_books="no"'])
    assert "true | false" in str(e.value)
