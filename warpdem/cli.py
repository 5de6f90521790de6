"""The ``warpdem`` command line: one subcommand per job.

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` that
registers the parser and sets ``func`` (called with the parsed namespace, returns
an exit status). Modules are imported lazily so ``warpdem model`` never imports Warp.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand name -> module providing ``add_parser``
SUBCOMMANDS: dict[str, str] = {
    "model": "model.cli",
    "run": "warpdem.run",
    "bench": "warpdem.bench",
    "replay": "warpdem.replay",
    "sweep": "warpdem.sweep.cli",
    "sweep-report": "warpdem.sweep.report",
    "study": "warpdem.study",
}


def int_at_least(low: int):
    """An argparse ``type``: an integer >= ``low``; a value out of range or not an integer is refused with a
    message that names the value and what is allowed (argparse adds the option's name)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: an integer >= {low})") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: an integer >= {low})")
        return v

    parse.__name__ = f"integer >= {low}"
    return parse


def _finite_float(text: str, zero_ok: bool) -> float:
    allowed = "a finite number >= 0" if zero_ok else "a finite number > 0"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {allowed})") from None
    if not ((0.0 <= v if zero_ok else 0.0 < v) and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{v:g} is out of range (allowed: {allowed})")
    return v


def positive_float(text: str) -> float:
    """An argparse ``type``: a finite number > 0."""
    return _finite_float(text, zero_ok=False)


def nonnegative_float(text: str) -> float:
    """An argparse ``type``: a finite number >= 0."""
    return _finite_float(text, zero_ok=True)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpdem",
        description="DEM of granular flow through an aperture (Warp, CPU/CUDA) and the free-fall arch model.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = None
    if argv:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, modname in SUBCOMMANDS.items():
        if wanted in SUBCOMMANDS and name != wanted:
            sub.add_parser(name, help=f"(see warpdem {name} --help)")
            continue
        importlib.import_module(modname).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
