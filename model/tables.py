"""The seed paper's Table 1 and Table 2 next to this model and Beverloo's law.

:func:`table1` and :func:`table2` return the numbers; :func:`format_seed_tables` prints
them as plain text (``warpdem model --seed-tables``). Errors are signed,
(predicted - measured) / measured * 100 %. Rows whose inputs the seed does not give
(Table 1 rows 2-4 have no particle diameter) carry the reason and no numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.arch import DEFAULT_CLOSURE, G_DEFAULT, KP_DEFAULT, ArchResult, predict
from model.beverloo import C_DEFAULT, K_DEFAULT, beverloo_slot
from model.inverse import SlotFit, fit_slot_length
from model.seed_data import TABLE1, TABLE2, Table1Row, Table2Row


def err_pct(pred: float, meas: float) -> float:
    """Signed error (pred - meas) / meas * 100 [%]."""
    return (pred - meas) / meas * 100.0


@dataclass(frozen=True)
class Table1Line:
    row: Table1Row
    #: None where the row's inputs are unknown
    result: ArchResult | None
    Q_beverloo: float | None
    #: why the row is not evaluated (or the model's failure reason); "" when evaluated
    note: str


@dataclass(frozen=True)
class Table2Lines:
    rows: tuple[Table2Row, ...]
    results: tuple[ArchResult, ...]
    #: Beverloo flows per unit length [m^2/s]
    Q_beverloo: np.ndarray
    #: slot length fitted to the measured column, one per law
    fit_eq5: SlotFit
    fit_eq6: SlotFit
    fit_beverloo: SlotFit
    #: mass flows [kg/s] with L = 4 D per row
    W4_eq5: np.ndarray
    W4_eq6: np.ndarray
    W4_beverloo: np.ndarray


def table1(
    *,
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
) -> list[Table1Line]:
    """Evaluate the model and Beverloo on the seed's Table 1 rows that have a particle diameter."""
    out = []
    for r in TABLE1:
        if r.d is None:
            out.append(Table1Line(r, None, None, f"not evaluated: {r.d_source}"))
            continue
        res = predict(r.d, r.D, r.phi_deg, r.eps, closure=closure, kp=kp, g=g)
        qb = float(beverloo_slot(r.d, r.D, r.eps, C=C, k=k, g=g))
        out.append(Table1Line(r, res, qb, "" if res.ok else res.reason))
    return out


def table2(
    *,
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
    weighting: str = "relative",
) -> Table2Lines:
    """Evaluate Table 2: L fitted to the measured column (per law) and L = 4 D."""
    rows = TABLE2
    results = tuple(predict(r.d, r.D, r.phi_deg, r.eps, closure=closure, kp=kp, g=g) for r in rows)
    bad = [r.row for r, res in zip(rows, results, strict=True) if not res.ok]
    if bad:
        raise ValueError(f"closure {closure} gives no flow for Table 2 rows {bad}")
    rho = np.array([r.rho for r in rows])
    D = np.array([r.D for r in rows])
    W = np.array([r.W_measured for r in rows])
    q5 = np.array([res.Q_eq5 for res in results])
    q6 = np.array([res.Q_eq6 for res in results])
    qb = np.array([beverloo_slot(r.d, r.D, r.eps, C=C, k=k, g=g) for r in rows])
    return Table2Lines(
        rows=rows,
        results=results,
        Q_beverloo=qb,
        fit_eq5=fit_slot_length(q5, W, rho, weighting=weighting),
        fit_eq6=fit_slot_length(q6, W, rho, weighting=weighting),
        fit_beverloo=fit_slot_length(qb, W, rho, weighting=weighting),
        W4_eq5=rho * 4 * D * q5,
        W4_eq6=rho * 4 * D * q6,
        W4_beverloo=rho * 4 * D * qb,
    )


def _fmt_err(pred: float, meas: float) -> str:
    return f"{err_pct(pred, meas):+6.1f}"


def _grid(header: list[str], rows: list[list[str]]) -> list[str]:
    full = [r for r in rows if len(r) == len(header)]
    widths = [max(len(h), *(len(r[i]) for r in full)) for i, h in enumerate(header)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=False)).rstrip()

    out = [line(header), line(["-" * w for w in widths])]
    for r in rows:
        if len(r) == len(header):
            out.append(line(r))
        else:  # a note row: the first cells, then free text
            out.append("  ".join(c.rjust(w) for c, w in zip(r[:-1], widths, strict=False)) + "  " + r[-1])
    return out


def _summary(name: str, errs: np.ndarray) -> str:
    return (
        f"  {name}: error {errs.min():+.1f} % .. {errs.max():+.1f} %, "
        f"rms {float(np.sqrt(np.mean(errs**2))):.1f} %"
    )


def format_seed_tables(
    *,
    closure: str = DEFAULT_CLOSURE,
    kp: float = KP_DEFAULT,
    g: float = G_DEFAULT,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
) -> str:
    """Plain-text Table 1 and Table 2 of the seed: measured, the paper's, ours (Eq. 5, Eq. 6), Beverloo."""
    out: list[str] = []
    out.append(
        f"Free-fall arch model, closure {closure} (kp = {kp:g}, g = {g:g} m/s^2); "
        f"Beverloo slot law C = {C:g}, k = {k:g} (assumed). err = (pred - meas)/meas, %."
    )
    out.append("")
    out.append("Table 1 (Mamtani 2011, glass beads; seed Table 1): flow per unit slot length, 1e-3 m^2/s")
    header = [
        "row",
        "d mm",
        "D mm",
        "eps",
        "phi",
        "meas",
        "paper",
        "err",
        "Eq5",
        "err",
        "Eq6",
        "err",
        "Bev",
        "err",
        "M",
        "S0 mm",
        "clip",
    ]
    rows = []
    for ln in table1(closure=closure, kp=kp, g=g, C=C, k=k):
        r = ln.row
        left = [
            str(r.row),
            "--" if r.d is None else f"{r.d * 1e3:.2f}",
            f"{r.D * 1e3:.1f}",
            f"{r.eps:.2f}",
            f"{r.phi_deg:.1f}",
            f"{r.Q_measured * 1e3:.2f}",
            f"{r.Q_paper * 1e3:.2f}",
            _fmt_err(r.Q_paper, r.Q_measured),
        ]
        res = ln.result
        if res is None or not res.ok:
            rows.append([*left, ln.note])
            continue
        assert res.Q_eq5 is not None and res.Q_eq6 is not None and ln.Q_beverloo is not None
        rows.append(
            [
                *left,
                f"{res.Q_eq5 * 1e3:.2f}",
                _fmt_err(res.Q_eq5, r.Q_measured),
                f"{res.Q_eq6 * 1e3:.2f}",
                _fmt_err(res.Q_eq6, r.Q_measured),
                f"{ln.Q_beverloo * 1e3:.2f}",
                _fmt_err(ln.Q_beverloo, r.Q_measured),
                f"{res.M:g}",
                f"{res.S0 * 1e3:.2f}",
                f"{res.clipped_fraction:.2f}",
            ]
        )
    out += _grid(header, rows)
    out.append("")

    t2 = table2(closure=closure, kp=kp, g=g, C=C, k=k)
    r0 = t2.rows[0]
    out.append(
        f"Table 2 (Ostadi, quartz sand d50 = {r0.d * 1e3:g} mm, eps = {r0.eps:g}, phi = {r0.phi_deg:g} deg, "
        f"rho = {r0.rho:g} kg/m^3; seed Table 2): mass flow of the slot, g/s"
    )
    out.append(
        "The slot length L is not given in the seed. (a) L fitted to the measured column, one L per law "
        "(least squares in relative error):"
    )
    out.append(
        f"  L(Eq5) = {t2.fit_eq5.L * 1e3:.2f} mm, L(Eq6) = {t2.fit_eq6.L * 1e3:.2f} mm, "
        f"L(Bev) = {t2.fit_beverloo.L * 1e3:.2f} mm"
    )
    header = ["row", "D mm", "meas", "paper", "err", "Eq5", "err", "Eq6", "err", "Bev", "err", "M", "S0 mm"]
    rows = []
    for i, (r, res) in enumerate(zip(t2.rows, t2.results, strict=True)):
        rows.append(
            [
                str(r.row),
                f"{r.D * 1e3:.1f}",
                f"{r.W_measured * 1e3:.1f}",
                f"{r.W_paper * 1e3:.1f}",
                _fmt_err(r.W_paper, r.W_measured),
                f"{t2.fit_eq5.W_model[i] * 1e3:.1f}",
                f"{t2.fit_eq5.errors_pct[i]:+6.1f}",
                f"{t2.fit_eq6.W_model[i] * 1e3:.1f}",
                f"{t2.fit_eq6.errors_pct[i]:+6.1f}",
                f"{t2.fit_beverloo.W_model[i] * 1e3:.1f}",
                f"{t2.fit_beverloo.errors_pct[i]:+6.1f}",
                f"{res.M:g}",
                f"{res.S0 * 1e3:.2f}",
            ]
        )
    out += _grid(header, rows)
    W = np.array([r.W_measured for r in t2.rows])
    paper = np.array([r.W_paper for r in t2.rows])
    out.append(_summary("paper", err_pct(paper, W)))
    out.append(_summary(f"Eq5, L = {t2.fit_eq5.L * 1e3:.2f} mm", t2.fit_eq5.errors_pct))
    out.append(_summary(f"Eq6, L = {t2.fit_eq6.L * 1e3:.2f} mm", t2.fit_eq6.errors_pct))
    out.append(_summary(f"Bev, L = {t2.fit_beverloo.L * 1e3:.2f} mm", t2.fit_beverloo.errors_pct))
    out.append("")
    out.append("(b) L = 4 D per row (the seed: the slot is 'four times' as long as wide):")
    header = ["row", "D mm", "L mm", "meas", "paper", "err", "Eq5", "err", "Eq6", "err", "Bev", "err"]
    rows = []
    for i, r in enumerate(t2.rows):
        rows.append(
            [
                str(r.row),
                f"{r.D * 1e3:.1f}",
                f"{4 * r.D * 1e3:.1f}",
                f"{r.W_measured * 1e3:.1f}",
                f"{r.W_paper * 1e3:.1f}",
                _fmt_err(r.W_paper, r.W_measured),
                f"{t2.W4_eq5[i] * 1e3:.1f}",
                _fmt_err(t2.W4_eq5[i], r.W_measured),
                f"{t2.W4_eq6[i] * 1e3:.1f}",
                _fmt_err(t2.W4_eq6[i], r.W_measured),
                f"{t2.W4_beverloo[i] * 1e3:.1f}",
                _fmt_err(t2.W4_beverloo[i], r.W_measured),
            ]
        )
    out += _grid(header, rows)
    out.append(_summary("Eq5, L = 4D", err_pct(t2.W4_eq5, W)))
    out.append(_summary("Eq6, L = 4D", err_pct(t2.W4_eq6, W)))
    out.append(_summary("Bev, L = 4D", err_pct(t2.W4_beverloo, W)))
    out.append(
        "The paper's predicted column is not monotone in D and cannot be reproduced by any rule with M "
        "rising in D (docs/arch-model.md)."
    )
    return "\n".join(out)
