"""``warpdem model``: JSON, table, seed tables, and the one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from model.arch import predict
from model.beverloo import beverloo_slot
from warpdem.cli import main

ROW1 = ["--d", "0.00227", "--D", "0.025", "--friction-angle", "25.3", "--porosity", "0.35"]
KEYS = {
    "M",
    "delta_alpha_deg",
    "alpha_deg",
    "R0",
    "S0",
    "D0",
    "Q_eq5",
    "Q_eq6",
    "Q_beverloo",
    "clipped_fraction",
    "closure",
    "status",
    "reason",
}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        rc = main(["model", *argv])
    except SystemExit as exc:  # argparse errors exit from inside parse_args
        rc = exc.code
    out, err = capsys.readouterr()
    return int(rc), out, err


def test_json_has_the_issue_keys_and_the_model_values(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run([*ROW1, "--json"], capsys)
    assert rc == 0 and err == ""
    data = json.loads(out)  # exactly one JSON object
    assert KEYS <= data.keys()
    assert "W_eq5" not in data  # only with a slot length
    ref = predict(2.27e-3, 25e-3, 25.3, 0.35)
    assert data["status"] == "OK" and data["closure"] == "A"
    assert data["M"] == 17
    for k in ("S0", "R0", "D0", "Q_eq5", "Q_eq6", "delta_alpha_deg", "alpha_deg"):
        assert data[k] == getattr(ref, k)  # JSON round-trips doubles exactly
    assert data["Q_beverloo"] == beverloo_slot(2.27e-3, 25e-3, 0.35)


def test_json_with_slot_length_gives_mass_flow(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run([*ROW1, "--slot-length", "0.1", "--density", "2500", "--json"], capsys)
    data = json.loads(out)
    assert rc == 0
    assert data["W_eq5"] == pytest.approx(2500 * 0.1 * data["Q_eq5"], rel=1e-15)  # W = rho L Q
    assert data["W_beverloo"] == pytest.approx(2500 * 0.1 * data["Q_beverloo"], rel=1e-15)
    assert data["units"]["W_eq5"] == "kg/s" and data["units"]["Q_eq5"] == "m^2/s"


def test_closure_option(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run([*ROW1, "--closure", "derived", "--json"], capsys)
    assert rc == 0
    assert json.loads(out)["Q_eq5"] == predict(2.27e-3, 25e-3, 25.3, 0.35, closure="derived").Q_eq5


def test_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run([*ROW1, "--slot-length", "0.1"], capsys)
    assert rc == 0
    assert "status: OK" in out and "Q_eq5" in out and "W_eq5" in out and "0.00629348" in out


def test_model_failure_is_reported_with_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    # D0 = 5.05 - 3 = 2.05 mm >= d but M = floor(3.97) = 3: no arch
    rc, out, _ = run(
        ["--d", "0.002", "--D", "0.00505", "--friction-angle", "25", "--porosity", "0.35", "--json"], capsys
    )
    data = json.loads(out)
    assert rc == 1
    assert data["status"] == "TOO_FEW_PARTICLES" and data["Q_eq5"] is None and data["M"] == 3


@pytest.mark.parametrize(
    ("argv", "option", "allowed"),
    [
        (["--d", "-0.001"], "--d", "> 0"),
        (["--d", "0"], "--d", "> 0"),
        (["--D", "-1"], "--D", "> 0"),
        (["--porosity", "1.0"], "--porosity", "[0, 1)"),
        (["--porosity", "-0.1"], "--porosity", "[0, 1)"),
        (["--friction-angle", "90"], "--friction-angle", "(0, 90)"),
        (["--friction-angle", "0"], "--friction-angle", "(0, 90)"),
        (["--friction-angle", "nan"], "--friction-angle", "(0, 90)"),
        (["--D", "0.002"], "--D", "> --d"),
        (["--closure", "B"], "--closure", "'A', 'A-real'"),
        (["--slot-length", "-1"], "--slot-length", "> 0"),
        (["--density", "0"], "--density", "> 0"),
    ],
)
def test_bad_input_is_one_line_exit_2(
    argv: list[str], option: str, allowed: str, capsys: pytest.CaptureFixture[str]
) -> None:
    base = dict(zip(ROW1[::2], ROW1[1::2], strict=True))
    base.update(dict(zip(argv[::2], argv[1::2], strict=True)))
    rc, out, err = run([x for kv in base.items() for x in kv], capsys)
    assert rc == 2
    assert out == ""
    assert err.count("\n") == 1 and err.endswith("\n")  # one line
    assert option in err and allowed in err


def test_missing_inputs_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(["--d", "0.002"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "--D" in err and "--seed-tables" in err


def test_seed_tables(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(["--seed-tables"], capsys)
    assert rc == 0
    assert "Table 1" in out and "Table 2" in out and "L(Eq5) =" in out and out.count("not evaluated") == 3
    rc, out, _ = run(["--seed-tables", "--json"], capsys)
    data = json.loads(out)
    assert rc == 0 and len(data["table1"]) == 4 and len(data["table2"]["rows"]) == 6
    assert data["table1"][1]["Q_eq5"] is None  # row 2: no d, nothing invented
    assert data["table2"]["fitted"]["L_eq5"] == pytest.approx(33.76e-3, abs=0.01e-3)  # see test_inverse


def test_python_dash_m_subprocess() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "warpdem", "model", *ROW1, "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["M"] == 17
    proc = subprocess.run(
        [sys.executable, "-m", "warpdem", "model", *ROW1[:6], "--porosity", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "--porosity" in proc.stderr
