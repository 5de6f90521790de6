"""Sweep files: points, ranges, links, seeds, and refusals that name the key path (no Dask, no Warp)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from warpdem.config import load_config, parse_override
from warpdem.sweep import SweepError, load_sweep
from warpdem.sweep.spec import toml_literal

ROOT = Path(__file__).resolve().parents[2]
CI_SCENE = ROOT / "configs" / "hopper2d_ci.toml"


def write(tmp_path: Path, body: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(f'base = "{CI_SCENE}"\n' + body)
    return p


def refused(tmp_path: Path, body: str) -> SweepError:
    with pytest.raises(SweepError) as ei:
        load_sweep(write(tmp_path, body))
    return ei.value


def test_shipped_sweeps_validate():
    for path in sorted((ROOT / "configs" / "sweeps").glob("*.toml")):
        s = load_sweep(path)
        assert s.points, path
        assert len(s.points) == s.point_count * len(s.seeds)


def test_ci_sweep_points_and_overrides():
    s = load_sweep(ROOT / "configs" / "sweeps" / "ci_sweep.toml")
    base_seed = load_config(CI_SCENE).scene.seed
    assert [p.name for p in s.points] == [f"p{i:04d}-s{base_seed}" for i in range(4)]
    # the grid is the Cartesian product, first key slowest; the link copies the friction
    got = [(p.params["geometry.aperture_m"], p.params["material.friction"]) for p in s.points]
    assert got == [(0.016, 0.3), (0.016, 0.7), (0.02, 0.3), (0.02, 0.7)]
    assert all(p.params["contact.wall.friction"] == p.params["material.friction"] for p in s.points)
    # the overrides reproduce the point exactly when applied to the base scene
    for p in s.points:
        cfg = load_config(CI_SCENE, p.overrides)
        assert cfg.geometry.aperture_m == p.params["geometry.aperture_m"]
        assert cfg.material.friction == p.params["material.friction"]
        assert cfg.contact.wall.friction == p.params["material.friction"]
        assert cfg.run.discharge_max_s == 0.3 and cfg.scene.seed == p.seed


def test_ranges_repeats_seeds_and_links(tmp_path):
    s = load_sweep(
        write(
            tmp_path,
            "repeats = 3\n"
            '[grid]\n"material.friction" = { start = 0.1, stop = 0.9, num = 5 }\n'
            '"particles.count" = { start = 100, stop = 350, step = 100 }\n'
            '[link]\n"geometry.width_m" = { from = "particles.count", scale = 1e-4, offset = 0.05 }\n',
        )
    )
    base_seed = load_config(CI_SCENE).scene.seed
    assert s.seeds == (base_seed, base_seed + 1, base_seed + 2)
    assert s.point_count == 5 * 3 and len(s.points) == 45
    mus = sorted({p.params["material.friction"] for p in s.points})
    assert mus == [0.1, 0.3, 0.5, 0.7, 0.9]  # tidied to 12 digits: exact decimal values
    counts = sorted({p.params["particles.count"] for p in s.points})
    assert counts == [100, 200, 300] and all(isinstance(c, int) for c in counts)  # stop 350 not reached
    for p in s.points:
        assert p.params["geometry.width_m"] == pytest.approx(0.05 + 1e-4 * p.params["particles.count"], rel=1e-12)
    # repeats of one point differ only in the seed
    first = [p for p in s.points if p.index == 0]
    assert [p.repeat for p in first] == [0, 1, 2]
    assert len({p.overrides[:-1] for p in first}) == 1 and len({p.digest for p in first}) == 3


def test_points_and_explicit_seeds(tmp_path):
    s = load_sweep(
        write(
            tmp_path,
            "seeds = [3, 11]\n"
            '[[points]]\n"material.friction" = 0.2\n'
            "[[points]]\nmaterial.friction = 0.6\ngeometry.aperture_m = 0.024\n",  # nested-table spelling
        )
    )
    assert [p.name for p in s.points] == ["p0000-s3", "p0000-s11", "p0001-s3", "p0001-s11"]
    assert s.points[2].params == {"material.friction": 0.6, "geometry.aperture_m": 0.024}
    assert s.parameters == ("material.friction", "geometry.aperture_m")


def test_random_sample_is_seeded_and_in_bounds(tmp_path):
    body = (
        "[random]\nn = 25\nseed = {seed}\n[random.params]\n"
        '"material.friction" = {{ low = 0.1, high = 0.9 }}\n'
        '"geometry.aperture_m" = {{ low = 0.012, high = 0.03, log = true }}\n'
        '"contact.damping_ratio" = {{ choices = [0.05, 0.1, 0.3] }}\n'
    )
    a = load_sweep(write(tmp_path, body.format(seed=1), "a.toml"))
    b = load_sweep(write(tmp_path, body.format(seed=1), "b.toml"))
    c = load_sweep(write(tmp_path, body.format(seed=2), "c.toml"))
    pa = [p.params for p in a.points]
    assert pa == [p.params for p in b.points]  # same seed, same sample
    assert pa != [p.params for p in c.points]
    assert all(0.1 <= p["material.friction"] < 0.9 for p in pa)
    assert all(0.012 <= p["geometry.aperture_m"] < 0.03 for p in pa)
    assert {p["contact.damping_ratio"] for p in pa} <= {0.05, 0.1, 0.3}


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        # unknown parameter key path: refused by the scene validator, with the sweep's key path
        ('[grid]\n"material.frictoin" = [0.3]\n', "grid.material.frictoin", "unknown key"),
        ('[set]\n"run.discharge_max" = 0.3\n[grid]\n"material.friction" = [0.3]\n', "set.run.discharge_max", "unknown"),
        ('[[points]]\n"geometry.apperture_m" = 0.02\n', "points.geometry.apperture_m", "unknown key"),
        # a known key with a value the scene refuses (friction >= 0), on the second grid value
        ('[grid]\n"material.friction" = [0.3, -0.5]\n', "grid.material.friction", "-0.5"),
        # empty ranges
        ('[grid]\n"material.friction" = []\n', "grid.material.friction", "empty range"),
        ('[grid]\n"material.friction" = { start = 0.1, stop = 0.9, num = 0 }\n', "grid.material.friction.num", "empty"),
        ('[grid]\n"material.friction" = { start = 0.9, stop = 0.1, step = 0.1 }\n', "grid.material.friction", "empty"),
        (
            '[random]\nn = 0\nseed = 1\n[random.params]\n"material.friction" = {low = 0.1, high = 0.2}\n',
            "random.n",
            "empty",
        ),
        (
            '[random]\nn = 3\nseed = 1\n[random.params]\n"material.friction" = {low = 0.5, high = 0.2}\n',
            "random.params.material.friction",
            "empty",
        ),
        ('repeats = 0\n[grid]\n"material.friction" = [0.3]\n', "repeats", "empty range"),
        ('seeds = []\n[grid]\n"material.friction" = [0.3]\n', "seeds", "empty range"),
        # unknown top-level key, reserved keys, structure
        ('repeat = 3\n[grid]\n"material.friction" = [0.3]\n', "repeat", "unknown top-level key"),
        ('[grid]\n"scene.seed" = [1, 2]\n', "grid.scene.seed", "reserved"),
        ('[set]\n"output.dir" = "x"\n[grid]\n"material.friction" = [0.3]\n', "set.output.dir", "reserved"),
        ('[grid]\n"material.friction" = [0.3]\n[[points]]\n"material.friction" = 0.3\n', "points", "exactly one"),
        ('[set]\n"material.friction" = 0.3\n[grid]\n"material.friction" = [0.3]\n', "set.material.friction", "also"),
        (
            '[grid]\n"material.friction" = [0.3]\n[link]\n"contact.wall.friction" = "material.frictio"\n',
            "link.contact.wall.friction.from",
            "not a swept parameter",
        ),
    ],
)
def test_bad_sweep_files_are_refused_with_the_key_path(tmp_path, body, key, words):
    e = refused(tmp_path, body)
    assert e.key == key, str(e)
    assert words in str(e), str(e)
    assert str(tmp_path / "s.toml") in str(e)  # the message names the sweep file


def test_missing_base_is_refused(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('base = "nowhere.toml"\n[grid]\n"material.friction" = [0.3]\n')
    with pytest.raises(SweepError) as ei:
        load_sweep(p)
    assert ei.value.key == "base" and "cannot read" in str(ei.value)


def test_cli_refuses_a_bad_file_before_anything_is_made(tmp_path, capsys):
    from warpdem.cli import main

    bad = write(tmp_path, '[grid]\n"material.frictoin" = [0.3]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    assert "grid.material.frictoin" in capsys.readouterr().err
    assert not out.exists()  # validation happens before any directory, cluster or task


@pytest.mark.parametrize(
    ("option", "value", "said"),
    [
        ("--workers", "0", "0 is out of range (allowed: an integer >= 1)"),
        ("--workers-per-gpu", "-1", "-1 is out of range (allowed: an integer >= 1)"),
        ("--time-limit-s", "-5", "-5 is out of range (allowed: a finite number > 0)"),
        ("--time-limit-s", "nan", "nan is out of range"),
        ("--time-limit-s", "soon", "'soon' is not a number"),
    ],
)
def test_cli_refuses_bad_counts_naming_the_option(tmp_path, capsys, option, value, said):
    """A worker count or time limit out of range is refused before anything is made (before: --workers 0
    quietly took one worker per core)."""
    from warpdem.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        main(["sweep", str(ROOT / "configs" / "sweeps" / "ci_sweep.toml"), "--out", str(out), option, value])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}: " in err and said in err
    assert not out.exists()


def test_cli_dry_run_lists_every_run(capsys):
    from warpdem.cli import main

    assert (
        main(["sweep", str(ROOT / "configs" / "sweeps" / "ci_sweep.toml"), "--dry-run", "--out", "/nonexistent"]) == 0
    )
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("p0")]
    assert len(lines) == 4 and all("to do" in ln for ln in lines)


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**62), max_value=2**62),
    st.floats(allow_nan=False),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=20),
)


@given(st.one_of(scalars, st.lists(st.one_of(st.integers(), st.floats(allow_nan=False)), max_size=4)))
def test_override_literals_round_trip_exactly(v):
    key, back = parse_override(f"a.b={toml_literal(v)}")
    assert key == "a.b"
    if isinstance(v, float) and math.isinf(v):
        assert back == v
    else:
        assert back == v and type(back) is type(v)
