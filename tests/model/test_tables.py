"""The seed's tables: transcription against the shared CSVs, and what --seed-tables prints."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from model.seed_data import TABLE1, TABLE2
from model.tables import format_seed_tables, table1, table2

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "validation"


def _rows(name: str) -> list[dict[str, str]]:
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"{path} not present (only in the project workspace / CI)")
    with path.open() as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def test_table1_transcription_matches_the_shared_csv() -> None:
    rows = _rows("seed_tang2022_table1_mamtani.csv")
    assert len(rows) == len(TABLE1)
    for src, t in zip(rows, TABLE1, strict=True):
        # the same printed numbers, converted mm -> m: 1e-12 relative is float rounding
        assert float(src["D_mm"]) * 1e-3 == pytest.approx(t.D, rel=1e-12)
        assert float(src["porosity_eps"]) == t.eps
        assert float(src["phi_p_deg"]) == t.phi_deg
        assert float(src["rho_p_kg_m3"]) == t.rho
        assert float(src["Q_measured_m2_s"]) == t.Q_measured
        assert float(src["Q_predicted_m2_s"]) == t.Q_paper
        assert float(src["error_pct_reported"]) == t.error_pct_paper
        d = src["d_mm_inferred"]
        assert (t.d is None) if not d else (float(d) * 1e-3 == pytest.approx(t.d, rel=1e-12))


def test_table2_transcription_matches_the_shared_csv() -> None:
    rows = _rows("seed_tang2022_table2_ostadi.csv")
    assert len(rows) == len(TABLE2)
    for src, t in zip(rows, TABLE2, strict=True):
        assert float(src["d50_mm"]) * 1e-3 == pytest.approx(t.d, rel=1e-12)  # mm -> m rounding
        assert float(src["D_mm"]) * 1e-3 == pytest.approx(t.D, rel=1e-12)
        assert float(src["porosity_eps"]) == t.eps and float(src["phi_p_deg"]) == t.phi_deg
        assert float(src["rho_p_kg_m3"]) == t.rho
        assert float(src["W_measured_g_s"]) * 1e-3 == pytest.approx(t.W_measured, rel=1e-12)  # g -> kg
        assert float(src["W_predicted_g_s"]) * 1e-3 == pytest.approx(t.W_paper, rel=1e-12)
        assert float(src["error_pct_reported"]) == t.error_pct_paper


def test_table1_rows_without_d_are_not_invented() -> None:
    lines = table1()
    assert lines[0].result is not None and lines[0].result.ok
    for ln in lines[1:]:
        assert ln.result is None and ln.Q_beverloo is None
        assert "no particle diameter" in ln.note


def test_table2_is_monotone_in_d_unlike_the_papers_column() -> None:
    t2 = table2()
    q = np.array([r.Q_eq5 for r in t2.results])
    D = np.array([r.D for r in t2.rows])
    assert np.all(np.diff(D) > 0)
    # the paper's printed predictions fall from row 5 to row 6 although D rises (arch-model.md, problem 2)
    assert np.diff([r.W_paper for r in t2.rows])[4] < 0
    # ours: M rises with D (9, 12, 12, 13, 14, 14) and so does the flow, on every row
    assert [r.M for r in t2.results] == [9, 12, 12, 13, 14, 14]
    assert np.all(np.diff(q) > 0)
    assert np.allclose(t2.W4_eq5, [r.rho * 4 * r.D for r in t2.rows] * q, rtol=1e-15, atol=0)  # W = rho 4D Q


def test_format_seed_tables_prints_everything_asked() -> None:
    text = format_seed_tables()
    for needle in (
        "Table 1",
        "Table 2",
        "meas",
        "paper",
        "Eq5",
        "Eq6",
        "Bev",
        "L(Eq5) = 33.76 mm",
        "L = 4 D",
        "not evaluated: d unknown",
    ):
        assert needle in text, needle
    assert text.count("not evaluated") == 3  # rows 2-4
    row1 = next(line for line in text.splitlines() if line.strip().startswith("1  2.27"))
    assert "6.29" in row1 and "6.63" in row1 and "6.65" in row1 and "6.22" in row1
