"""Writer options, schedules, thinning and WriterSet (no mcap/rerun needed)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from tests.recording.synth import packing_frame
from warpdem.frame import ALL_FIELDS, CONTACT_FIELDS, PARTICLE_FIELDS, Frame
from warpdem.writers import McapOptions, RerunOptions, Schedule, WriterSet, thin_frame
from warpdem.writers.base import ScheduledWriter, contact_keep_mask

# ------------------------------------------------------------------------------------------------
# options


def test_defaults() -> None:
    o = McapOptions()
    assert o.streams == ("particles", "contacts", "scalars")
    assert o.every_s == 0.01 and o.every_steps is None
    assert o.compression == "zstd" and not o.foxglove and not o.thinning
    assert RerunOptions(every_steps=5).every_s is None
    # canonical order, lists accepted
    assert McapOptions(streams=["scalars", "contacts"]).streams == ("contacts", "scalars")
    assert McapOptions(roi_lo_m=[0, 0], roi_hi_m=[1, 2]).roi_hi_m == (1.0, 2.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"streams": ()}, "streams must be a non-empty list"),
        ({"streams": ("particles", "particles")}, "distinct"),
        ({"streams": ("forces",)}, "streams must be"),
        ({"every_steps": 0}, "every_steps must be an integer >= 1"),
        ({"every_steps": 2.5}, "every_steps must be an integer"),
        ({"every_steps": 5, "every_s": 0.1}, "not both"),
        ({"every_s": -1.0}, "every_s must be"),
        ({"every_s": float("nan")}, "every_s must be"),
        ({"t_start_s": -0.1}, "t_start_s must be"),
        ({"t_start_s": 1.0, "t_end_s": 0.5}, "t_end_s must be"),
        ({"contact_min_force_N": -1}, "contact_min_force_N"),
        ({"contact_top_fraction": 0.0}, "contact_top_fraction must be in (0, 1]"),
        ({"contact_top_fraction": 1.5}, "contact_top_fraction"),
        ({"roi_lo_m": (0, 0)}, "give both roi_lo_m and roi_hi_m"),
        ({"roi_lo_m": (0, 0), "roi_hi_m": (1, 0)}, "lo < hi"),
        ({"roi_lo_m": (0, 0), "roi_hi_m": (1, 1, 1)}, "2 or 3 finite numbers"),
        ({"path": ""}, "path must be"),
        ({"compression": "gzip"}, "compression must be one of"),
        ({"chunk_size_bytes": 10}, "chunk_size_bytes must be"),
        ({"foxglove": "yes"}, "foxglove must be"),
    ],
)
def test_bad_mcap_options(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        McapOptions(**kwargs)


def test_from_table_key_paths() -> None:
    assert McapOptions.from_table({"every_steps": 3}).every_steps == 3
    with pytest.raises(ValueError, match=r"^output\.mcap\.colour: unknown key"):
        McapOptions.from_table({"colour": 1}, "output.mcap")
    with pytest.raises(ValueError, match=r"^output\.rerun\.every_s: must be"):
        RerunOptions.from_table({"every_s": 0}, "output.rerun")
    with pytest.raises(ValueError, match=r"^output\.rerun\.spawn"):
        RerunOptions.from_table({"spawn": 1}, "output.rerun")


def test_from_config_object() -> None:
    @dataclass(frozen=True)
    class Cfg:  # what the config module's recorder dataclass looks like
        streams: tuple = ("contacts",)
        every_steps: int | None = 7
        every_s: float | None = 0.01  # its default stays even when every_steps is given
        compression: str = "lz4"

    o = McapOptions.from_config(Cfg())
    assert (o.streams, o.every_steps, o.every_s, o.compression) == (("contacts",), 7, None, "lz4")


# ------------------------------------------------------------------------------------------------
# schedule


def _steps(opts: McapOptions, dt: float, limit: int = 10_000) -> list[int]:
    s = Schedule(opts, dt)
    out, k = [], -1
    while True:
        k = s.next_step(k)
        if k is None or k > limit:
            return out
        out.append(k)


def test_schedule_every_steps() -> None:
    assert _steps(McapOptions(every_steps=4, t_end_s=1.0), 0.1) == [0, 4, 8]
    # window start rounds up to the next multiple of every_steps; end inclusive
    assert _steps(McapOptions(every_steps=3, t_start_s=0.25, t_end_s=0.9), 0.1) == [3, 6, 9]


def test_schedule_every_s() -> None:
    # dt = 1e-4 s, every 1 ms -> every 10 steps, exactly, despite 0.001/0.0001 rounding
    st = _steps(McapOptions(every_s=1e-3, t_end_s=0.01), 1e-4)
    assert st == list(range(0, 101, 10))
    # output times not on the step grid: first step at or after each time
    st = _steps(McapOptions(every_s=0.25, t_start_s=0.1, t_end_s=1.0), 0.1)
    assert st == [1, 4, 6, 9]  # t = 0.1, 0.35 -> 0.4, 0.6, 0.85 -> 0.9
    # every_s below dt: every step of the window
    assert _steps(McapOptions(every_s=1e-6, t_start_s=0.2, t_end_s=0.5), 0.1) == [2, 3, 4, 5]
    # next_step from an arbitrary step (the loop may ask after a jump)
    s = Schedule(McapOptions(every_s=1e-3), 1e-4)
    assert s.next_step(12345) == 12350 and s.next_step(12350) == 12360


def test_schedule_rejects_bad_dt() -> None:
    with pytest.raises(ValueError, match="dt must be"):
        Schedule(McapOptions(), 0.0)


# ------------------------------------------------------------------------------------------------
# thinning


def test_thinning_threshold_top_fraction_roi() -> None:
    fr = packing_frame(400, seed=3)
    fn = fr.fn
    # threshold
    k = thin_frame(fr, McapOptions(contact_min_force_N=0.05))
    assert np.array_equal(k.fn, fn[fn >= 0.05]) and np.array_equal(k.i, fr.i[fn >= 0.05])
    assert k.position is fr.position  # particles untouched without ROI
    # top fraction: the ceil(f m) strongest, in the original order
    k = thin_frame(fr, McapOptions(contact_top_fraction=0.1))
    n_keep = int(np.ceil(0.1 * fn.size))
    assert k.fn.size == n_keep
    assert k.fn.min() >= np.sort(fn)[-n_keep]
    idx = np.flatnonzero(np.isin(fn, k.fn))
    assert np.array_equal(fr.j[idx], k.j)
    # threshold, then top fraction of what is left
    k = thin_frame(fr, McapOptions(contact_min_force_N=0.05, contact_top_fraction=0.5))
    assert k.fn.size == int(np.ceil(0.5 * np.count_nonzero(fn >= 0.05)))
    # region of interest: particles by centre, contacts by contact point (inclusive)
    lo, hi = (0.0, 0.0), (0.01, 0.008)
    k = thin_frame(fr, McapOptions(roi_lo_m=lo, roi_hi_m=hi))
    pin = np.all((fr.position >= lo) & (fr.position <= hi), axis=1)
    cin = np.all((fr.point >= lo) & (fr.point <= hi), axis=1)
    assert np.array_equal(k.id, fr.id[pin]) and np.array_equal(k.spin, fr.spin[pin])
    assert np.array_equal(k.ft, fr.ft[cin]) and 0 < cin.sum() < cin.size
    # the input frame is not modified
    assert fr.fn is fn and fr.fn.size == fn.size


def test_top_fraction_ties_are_deterministic() -> None:
    fr = Frame(step=0, time=0.0, dim=2, fn=np.array([1.0, 2.0, 2.0, 2.0, 0.5]))
    m = contact_keep_mask(fr, McapOptions(contact_top_fraction=0.4))
    assert m.tolist() == [False, True, True, False, False]  # first two of the tied strongest


# ------------------------------------------------------------------------------------------------
# WriterSet and the base class


class _Rec(ScheduledWriter):
    def __init__(self, opts: McapOptions) -> None:
        super().__init__(opts)
        self.got: list[int] = []
        self.closes = 0

    def _open(self, meta, dt, dim) -> None:  # noqa: ANN001
        pass

    def _write(self, frame: Frame) -> None:
        self.got.append(frame.step)

    def _close(self) -> None:
        self.closes += 1


def test_writerset_union_of_fields_and_min_step() -> None:
    a = _Rec(McapOptions(streams=("scalars",), every_steps=2))
    b = _Rec(McapOptions(streams=("contacts",), every_steps=3))
    assert a.fields == {"scalars"} and b.fields == set(CONTACT_FIELDS)
    ws = WriterSet([a, b])
    ws.open({}, 0.01, 2)
    seen = []
    step = 0
    while (nxt := ws.next_step) is not None and nxt <= 12:
        step = nxt
        f = ws.fields(step)
        seen.append((step, f))
        ws.write(Frame(step=step, time=step * 0.01, dim=2))
    assert [s for s, _ in seen] == [0, 2, 3, 4, 6, 8, 9, 10, 12]
    assert dict(seen)[6] == {"scalars"} | set(CONTACT_FIELDS)
    assert dict(seen)[3] == set(CONTACT_FIELDS) and dict(seen)[4] == {"scalars"}
    assert a.got == [0, 2, 4, 6, 8, 10, 12] and b.got == [0, 3, 6, 9, 12]
    ws.close()
    ws.close()
    assert a.closes == b.closes == 1 and ws.next_step is None
    assert ALL_FIELDS >= a.fields | b.fields
    assert _Rec(McapOptions()).fields == set(PARTICLE_FIELDS) | set(CONTACT_FIELDS) | {"scalars"}


def test_writerset_writes_a_passed_step() -> None:
    a = _Rec(McapOptions(every_steps=10))
    ws = WriterSet([a])
    ws.open({}, 0.1, 2)
    ws.write(Frame(step=0, time=0.0, dim=2))
    assert not ws.due(9) and ws.due(13)  # the loop overshot step 10: still due
    ws.write(Frame(step=13, time=1.3, dim=2))
    assert a.got == [0, 13] and ws.next_step == 20


def test_close_during_write_is_deferred() -> None:
    """A SIGINT handler calling close() in the middle of write(): the close waits for the write."""

    class Slow(_Rec):
        def _write(self, frame: Frame) -> None:
            self.close()  # what a signal handler would do here
            assert not self.closed and self.closes == 0
            super()._write(frame)

    w = Slow(McapOptions(every_steps=1))
    w.open({}, 1.0, 2)
    w.write(Frame(step=0, time=0.0, dim=2))
    assert w.got == [0] and w.closed and w.closes == 1
    w.write(Frame(step=1, time=1.0, dim=2))  # after close: ignored
    assert w.got == [0] and w.next_step(1) is None


def test_package_import_is_light() -> None:
    """Importing the writers, measures and replay modules imports neither mcap, rerun, matplotlib
    nor warp (replay must run on a machine without a GPU or a compiler)."""
    code = (
        "import sys, warpdem.writers, warpdem.writers.mcap_writer, warpdem.writers.rerun_writer, "
        "warpdem.measure.arch, warpdem.measure.forcechain, warpdem.replay\n"
        "bad = [m for m in ('mcap', 'rerun', 'matplotlib', 'warp') if m in sys.modules]\n"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
