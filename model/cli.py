"""``warpdem model``: the free-fall arch model and Beverloo's slot law from the command line.

    warpdem model --d 0.00227 --D 0.025 --friction-angle 25.3 --porosity 0.35 [--closure A]
                  [--density 2580] [--slot-length L] [--json]
    warpdem model --seed-tables [--closure A] [--json]

SI units. Exit status: 0 model evaluated, 1 the model has no arch for these inputs (the
reason is printed; with ``--json`` in ``status``/``reason``), 2 bad input (one line on
stderr naming the option and its allowed range).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import NoReturn

from model.arch import CLOSURES, DEFAULT_CLOSURE, G_DEFAULT, KP_DEFAULT, ArchResult, Reason, predict
from model.beverloo import C_DEFAULT, K_DEFAULT, beverloo_slot

#: particle density used when --density is not given: glass beads of the seed's DEM [kg/m^3]
DENSITY_DEFAULT = 2580.0

_UNITS = {
    "M": "-",
    "delta_alpha_deg": "deg",
    "alpha_deg": "deg",
    "R0": "m",
    "S0": "m",
    "D0": "m",
    "Q_eq5": "m^2/s",
    "Q_eq6": "m^2/s",
    "Q_beverloo": "m^2/s",
    "W_eq5": "kg/s",
    "W_eq6": "kg/s",
    "W_beverloo": "kg/s",
    "clipped_fraction": "-",
    "eq1_residual": "-",
}


def _number(option: str, ok: Callable[[float], bool], rng: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number {rng}; got {text!r}") from None
        if not (math.isfinite(value) and ok(value)):
            raise argparse.ArgumentTypeError(f"must be {rng}; got {text}")
        return value

    parse.__name__ = option  # argparse names the type in some messages
    return parse


_POSITIVE_M = _number("length", lambda v: v > 0.0, "> 0 (metres)")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``warpdem model`` on the dispatcher's subparsers; sets ``func=run``."""
    p = subparsers.add_parser(
        "model",
        help="free-fall arch model (Tang, Chan & Zhu 2022) and Beverloo's slot law",
        description="Free-fall arch model (Eq. 1-6 of Tang, Chan & Zhu 2022) for a slot of width D, "
        "with Beverloo's slot law as baseline. SI units. See docs/arch-model.md.",
    )
    p.add_argument("--d", type=_POSITIVE_M, metavar="M", help="particle diameter [m], > 0")
    p.add_argument("--D", type=_POSITIVE_M, metavar="M", help="slot width [m], > d")
    p.add_argument(
        "--friction-angle",
        type=_number("angle", lambda v: 0.0 < v < 90.0, "in (0, 90) degrees"),
        metavar="DEG",
        help="interparticle friction angle [deg], in (0, 90)",
    )
    p.add_argument(
        "--porosity",
        type=_number("porosity", lambda v: 0.0 <= v < 1.0, "in [0, 1)"),
        metavar="EPS",
        help="porosity at the aperture [-], in [0, 1)",
    )
    p.add_argument(
        "--closure",
        choices=list(CLOSURES),
        default=DEFAULT_CLOSURE,
        help=f"closure of Eq. 1 (default {DEFAULT_CLOSURE}; docs/arch-model.md)",
    )
    p.add_argument(
        "--density",
        type=_number("density", lambda v: v > 0.0, "> 0 (kg/m^3)"),
        default=None,
        metavar="RHO",
        help=f"particle density [kg/m^3], > 0, for mass flows (default {DENSITY_DEFAULT:g}, glass beads)",
    )
    p.add_argument(
        "--slot-length",
        type=_POSITIVE_M,
        default=None,
        metavar="L",
        help="slot length [m], > 0: adds mass flows W = rho L Q",
    )
    p.add_argument(
        "--kp",
        type=_number("kp", lambda v: v >= 0.0, ">= 0"),
        default=KP_DEFAULT,
        help=f"D0 = D - kp d (default {KP_DEFAULT:g})",
    )
    p.add_argument(
        "--beverloo-c",
        type=_number("C", lambda v: v > 0.0, "> 0"),
        default=C_DEFAULT,
        metavar="C",
        help=f"Beverloo discharge coefficient (default {C_DEFAULT:g}, an assumption)",
    )
    p.add_argument(
        "--beverloo-k",
        type=_number("k", lambda v: v >= 0.0, ">= 0"),
        default=K_DEFAULT,
        metavar="K",
        help=f"Beverloo empty-annulus coefficient (default {K_DEFAULT:g}, an assumption)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--seed-tables",
        action="store_true",
        help="print the seed's Table 1 and Table 2 next to this model and Beverloo",
    )

    def one_line_error(message: str) -> NoReturn:
        sys.stderr.write(f"{p.prog}: error: {message}\n")
        sys.exit(2)

    p.error = one_line_error  # type: ignore[method-assign]  # one line, no usage block
    p.set_defaults(func=run)
    return p


def _error(message: str) -> int:
    sys.stderr.write(f"warpdem model: error: {message}\n")
    return 2


def result_dict(
    res: ArchResult,
    *,
    Q_beverloo: float,
    density: float,
    density_given: bool,
    slot_length: float | None,
    beverloo_c: float,
    beverloo_k: float,
) -> dict[str, object]:
    """The JSON object of one evaluation (SI units; null where the model gives no value)."""
    out: dict[str, object] = {
        "status": res.status.name,
        "reason": res.reason,
        "closure": res.closure,
        "M": res.M,
        "delta_alpha_deg": res.delta_alpha_deg,
        "alpha_deg": res.alpha_deg,
        "R0": res.R0,
        "S0": res.S0,
        "D0": res.D0,
        "Q_eq5": res.Q_eq5,
        "Q_eq6": res.Q_eq6,
        "Q_beverloo": Q_beverloo,
        "clipped_fraction": res.clipped_fraction,
        "eq1_residual": res.eq1_residual,
        "sign_changes": res.sign_changes,
    }
    if slot_length is not None:
        out["W_eq5"] = res.mass_flow(density, slot_length, "eq5")
        out["W_eq6"] = res.mass_flow(density, slot_length, "eq6")
        out["W_beverloo"] = density * slot_length * Q_beverloo
    out["inputs"] = {
        "d": res.d,
        "D": res.D,
        "friction_angle_deg": res.phi_deg,
        "porosity": res.eps,
        "density": density,
        "density_source": "given" if density_given else "default (glass beads)",
        "slot_length": slot_length,
        "kp": res.kp,
        "g": res.g,
        "beverloo_C": beverloo_c,
        "beverloo_k": beverloo_k,
    }
    out["units"] = {k: v for k, v in _UNITS.items() if k in out}
    return out


def _fmt(value: object) -> str:
    if value is None:
        return "--"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def format_result(data: dict[str, object]) -> str:
    """Plain-text table of :func:`result_dict`."""
    inp = data["inputs"]
    assert isinstance(inp, dict)
    lines = [
        f"free-fall arch model, closure {data['closure']}: d = {inp['d']:g} m, D = {inp['D']:g} m, "
        f"phi = {inp['friction_angle_deg']:g} deg, eps = {inp['porosity']:g}",
        f"status: {data['status']} ({data['reason']})",
        "",
    ]
    labels = {
        "M": "particles in the arch",
        "delta_alpha_deg": "angle between neighbours",
        "alpha_deg": "half centre angle",
        "R0": "arch radius",
        "S0": "apex height above the aperture (Eq. 2)",
        "D0": "effective opening D - kp d",
        "Q_eq5": "flow per unit length, Eq. 5",
        "Q_eq6": "flow per unit length, Eq. 6",
        "Q_beverloo": f"Beverloo (C = {inp['beverloo_C']:g}, k = {inp['beverloo_k']:g})",
        "W_eq5": "mass flow, Eq. 5",
        "W_eq6": "mass flow, Eq. 6",
        "W_beverloo": "mass flow, Beverloo",
        "clipped_fraction": "clipped fraction of Eq. 5",
        "eq1_residual": "Eq. 1 residual at the root",
    }
    rows = [(k, _fmt(data[k]), _UNITS[k], labels[k]) for k in labels if k in data]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines += [f"{k.ljust(w[0])}  {v.rjust(w[1])}  {u.ljust(w[2])}  {lab}" for k, v, u, lab in rows]
    if "W_eq5" in data:
        lines.append(
            f"(mass flows with slot length {inp['slot_length']:g} m, density {inp['density']:g} kg/m^3, "
            f"{inp['density_source']})"
        )
    return "\n".join(lines)


def _seed_tables(args: argparse.Namespace) -> int:
    from model.tables import format_seed_tables, table1, table2

    kw = dict(closure=args.closure, kp=args.kp, C=args.beverloo_c, k=args.beverloo_k)
    if not args.json:
        print(format_seed_tables(**kw))
        return 0
    t1 = [
        {
            "row": ln.row.row,
            "d": ln.row.d,
            "Q_measured": ln.row.Q_measured,
            "Q_paper": ln.row.Q_paper,
            "Q_eq5": ln.result.Q_eq5 if ln.result else None,
            "Q_eq6": ln.result.Q_eq6 if ln.result else None,
            "Q_beverloo": ln.Q_beverloo,
            "note": ln.note,
        }
        for ln in table1(**kw)
    ]
    t2 = table2(**kw)
    rows2 = [
        {
            "row": r.row,
            "D": r.D,
            "W_measured": r.W_measured,
            "W_paper": r.W_paper,
            "W_eq5_fitted_L": float(t2.fit_eq5.W_model[i]),
            "W_eq6_fitted_L": float(t2.fit_eq6.W_model[i]),
            "W_beverloo_fitted_L": float(t2.fit_beverloo.W_model[i]),
            "W_eq5_L4D": float(t2.W4_eq5[i]),
            "W_eq6_L4D": float(t2.W4_eq6[i]),
            "W_beverloo_L4D": float(t2.W4_beverloo[i]),
        }
        for i, r in enumerate(t2.rows)
    ]
    fits = {"L_eq5": t2.fit_eq5.L, "L_eq6": t2.fit_eq6.L, "L_beverloo": t2.fit_beverloo.L}
    print(
        json.dumps(
            {"closure": args.closure, "table1": t1, "table2": {"fitted": fits, "rows": rows2}},
            allow_nan=False,
        )
    )
    return 0


def run(args: argparse.Namespace) -> int:
    """Entry point of ``warpdem model`` (called with the parsed namespace); returns the exit status."""
    if args.seed_tables:
        return _seed_tables(args)
    missing = [
        opt
        for opt, v in (
            ("--d", args.d),
            ("--D", args.D),
            ("--friction-angle", args.friction_angle),
            ("--porosity", args.porosity),
        )
        if v is None
    ]
    if missing:
        return _error(
            f"missing {', '.join(missing)} (give --d, --D, --friction-angle, --porosity, or --seed-tables)"
        )
    if not args.D > args.d:
        return _error(
            f"argument --D: must be > --d (the particle diameter); got D = {args.D:g} m, d = {args.d:g} m"
        )
    res = predict(args.d, args.D, args.friction_angle, args.porosity, closure=args.closure, kp=args.kp)
    qb = float(beverloo_slot(args.d, args.D, args.porosity, C=args.beverloo_c, k=args.beverloo_k))
    data = result_dict(
        res,
        Q_beverloo=qb,
        density=DENSITY_DEFAULT if args.density is None else args.density,
        density_given=args.density is not None,
        slot_length=args.slot_length,
        beverloo_c=args.beverloo_c,
        beverloo_k=args.beverloo_k,
    )
    if args.json:
        print(json.dumps(data, allow_nan=False))
    else:
        print(format_result(data))
    return 0 if res.status == Reason.OK else 1


__all__ = ["add_parser", "run", "result_dict", "format_result", "DENSITY_DEFAULT", "G_DEFAULT"]
