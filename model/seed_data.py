"""The seed paper's Table 1 and Table 2, as printed (kept in the package so users need nothing else).

Source: Tang Y., Chan D., Zhu D. (2022) "The modeling of free-fall arch formation in
granular flow through an aperture", Frontiers in Physics 10:963495,
doi 10.3389/fphy.2022.963495 -- Table 1 (experiments of Mamtani K.B. 2011, M.S. thesis,
University of Florida: glass beads, slot orifice) and Table 2 (experiments of Ostadi,
seed ref. 44: non-uniform quartz sand, slot in a vertical plane).
Transcribed from ``shared/reference/validation/seed_tang2022_table{1_mamtani,2_ostadi}.csv``;
tests/model/test_tables.py checks these numbers against those files where they exist.

Only printed numbers are here. Table 1 gives no particle diameter: row 1's d = 2.27 mm is
the seed's DEM particle size for "Mamtani's experiment" (same density, 2580 kg/m^3), an
inference marked as such; rows 2-4 have no known d (None).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Table1Row:
    """One row of the seed's Table 1 (SI units)."""

    row: int
    #: particle diameter [m]; None where the seed gives none
    d: float | None
    #: where d comes from
    d_source: str
    #: slot width [m]
    D: float
    #: porosity [-]
    eps: float
    #: interparticle friction angle [deg]
    phi_deg: float
    #: particle density [kg/m^3]
    rho: float
    #: measured and the paper's predicted volumetric flow per unit slot length [m^2/s]
    Q_measured: float
    Q_paper: float
    #: error as printed (unsigned) [%]
    error_pct_paper: float


@dataclass(frozen=True)
class Table2Row:
    """One row of the seed's Table 2 (SI units; mass flows of the whole slot)."""

    row: int
    #: median particle diameter d50 [m]
    d: float
    D: float
    eps: float
    phi_deg: float
    rho: float
    #: measured and the paper's predicted mass flow [kg/s] (printed in g/s)
    W_measured: float
    W_paper: float
    #: error as printed (signed) [%]
    error_pct_paper: float


_D_ROW1 = "2.27 mm: the seed's DEM of Mamtani's experiment (inferred, same density)"
_D_NONE = "d unknown (the seed gives no particle diameter for this row)"

TABLE1: tuple[Table1Row, ...] = (
    Table1Row(1, 2.27e-3, _D_ROW1, 25e-3, 0.35, 25.3, 2580.0, 6.22e-3, 6.50e-3, 4.43),
    Table1Row(2, None, _D_NONE, 25e-3, 0.35, 25.6, 2500.0, 7.28e-3, 6.90e-3, 5.26),
    Table1Row(3, None, _D_NONE, 25e-3, 0.36, 21.4, 2450.0, 8.22e-3, 8.30e-3, 0.95),
    Table1Row(4, None, _D_NONE, 25e-3, 0.36, 22.9, 2490.0, 8.57e-3, 8.40e-3, 1.96),
)

TABLE2: tuple[Table2Row, ...] = (
    Table2Row(1, 2.6e-3, 15.4e-3, 0.31, 35.0, 2667.0, 263.77e-3, 308.24e-3, 17.0),
    Table2Row(2, 2.6e-3, 20.0e-3, 0.31, 35.0, 2667.0, 429.40e-3, 368.24e-3, -14.0),
    Table2Row(3, 2.6e-3, 21.0e-3, 0.31, 35.0, 2667.0, 463.83e-3, 378.82e-3, -18.0),
    Table2Row(4, 2.6e-3, 21.6e-3, 0.31, 35.0, 2667.0, 480.06e-3, 541.76e-3, 13.0),
    Table2Row(5, 2.6e-3, 23.4e-3, 0.31, 35.0, 2667.0, 568.55e-3, 576.47e-3, 1.0),
    Table2Row(6, 2.6e-3, 23.8e-3, 0.31, 35.0, 2667.0, 587.56e-3, 512.94e-3, -13.0),
)
