"""Scene config: validation errors (key path + value in the message), overrides, shipped configs."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from warpdem.config import (
    Config,
    ConfigError,
    McapConfig,
    RerunConfig,
    config_from_dict,
    config_to_dict,
    config_to_toml,
    default_config_path,
    load_config,
    parse_override,
)
from warpdem.fill import make_rng, sample_diameters

# the hopper scenes (configs/drum3d.toml is a drum scene, warpdem.drum: tests/verification/test_rotating_drum.py)
CONFIGS = sorted(p for p in (Path(__file__).resolve().parents[2] / "configs").glob("*.toml") if p.name != "drum3d.toml")

BASE = {
    "scene": {"name": "t", "dim": 2, "seed": 1},
    "particles": {"count": 100, "density_kg_m3": 2500.0, "diameter_m": 0.004},
    "material": {"friction": 0.5},
    "contact": {"kn_N_m": 1e5, "kt_N_m": 1e5, "damping_ratio": 0.1},
    "geometry": {"kind": "silo2d", "width_m": 0.1, "aperture_m": 0.02},
}


def make(**patch) -> dict:
    """BASE with ``{"section.key": value}`` patches (value ``...`` deletes the key)."""
    d = copy.deepcopy(BASE)
    for path, v in patch.items():
        *tables, key = path.split("__")
        node = d
        for t in tables:
            node = node.setdefault(t, {})
        if v is ...:
            node.pop(key, None)
        else:
            node[key] = v
    return d


def test_base_validates_with_defaults():
    cfg = config_from_dict(BASE)
    assert cfg.numerics.dt_fraction == 0.05 and cfg.numerics.dt_s is None
    assert cfg.particles.thickness_m == 1.0  # PFC2D convention
    assert cfg.contact.clip_normal is True and cfg.contact.tangential_damping_ratio == 0.0
    assert cfg.contact.wall.friction == 0.5 and cfg.contact.wall.kn_N_m == 1e5  # wall defaults = particle
    assert cfg.output.mcap is None and cfg.output.rerun is None
    assert cfg.output.dir == "runs/t"


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_shipped_config_validates_and_round_trips(path: Path):
    cfg = load_config(path)
    assert isinstance(cfg, Config)
    assert cfg.particle_count >= 1 and cfg.fill_height_m > 0 and cfg.dt_s > 0
    assert config_from_dict(config_to_dict(cfg)) == cfg
    assert config_from_dict(tomllib.loads(config_to_toml(cfg))) == cfg


def test_shipped_configs_present():
    names = {p.name for p in CONFIGS}
    assert {
        "hopper2d_seed.toml",
        "hopper2d_ci.toml",
        "wedge2d.toml",
        "hopper3d_slot.toml",
        "hopper3d_orifice.toml",
    } <= names
    assert default_config_path().name == "hopper2d_seed.toml" and default_config_path().exists()


def test_seed_config_values():
    cfg = load_config(default_config_path())
    assert cfg.dim == 2 and cfg.geometry.kind == "silo2d"
    assert cfg.particles.size.kind == "monodisperse" and cfg.particles.size.d_min_m == 2.27e-3
    assert cfg.particles.density_kg_m3 == 2580.0 and cfg.material.friction == 0.5
    assert cfg.contact.kn_N_m == cfg.contact.kt_N_m == 1e5 and cfg.contact.damping_ratio == 0.1
    assert cfg.geometry.width_m == 0.2 and cfg.geometry.aperture_m == 0.025
    assert cfg.geometry.orifice_offset_m == 0.0
    assert cfg.particle_count == 12000
    # "about 0.28 m": the estimate from packing_fraction 0.85 (tolerance: "about", +-5 %)
    assert cfg.fill_height_m == pytest.approx(0.28, rel=0.05)
    # critical step: the frictional pair's tangential mode is the stiffest, omega^2 = 2 kt * 3/m for
    # discs (spin coupling, I = m r^2/2), so dt_crit = 2 sqrt(m/(6 kt)), m = rho pi r^2 t (computed here)
    m = 2580.0 * math.pi * (2.27e-3 / 2) ** 2 * 1.0
    assert cfg.critical_dt_s == pytest.approx(2 * math.sqrt(m / (6 * 1e5)), rel=1e-12)


# ---- error table: (patch, key path expected in the message, value text expected) -------------
BAD = [
    ({"geometry__aperture_mm": 0.02}, "geometry.aperture_mm", "0.02"),  # unknown key
    ({"numerics__dtt": 1e-5}, "numerics.dtt", "1e-05"),
    ({"bogus__x": 1}, "bogus", "{'x': 1}"),
    ({"particles__count": "many"}, "particles.count", "'many'"),  # wrong types
    ({"particles__count": 100.5}, "particles.count", "100.5"),
    ({"contact__kn_N_m": True}, "contact.kn_N_m", "True"),
    ({"contact__clip_normal": 1}, "contact.clip_normal", "1"),
    ({"scene__dim": 4}, "scene.dim", "4"),
    ({"scene__seed": -1}, "scene.seed", "-1"),
    ({"contact__kn_N_m": ...}, "contact.kn_N_m", "missing"),  # missing values
    ({"scene__name": ...}, "scene.name", "missing"),
    ({"particles__diameter_m": ...}, "particles.diameter_m", "missing"),
    ({"geometry__aperture_m": -0.01}, "geometry.aperture_m", "-0.01"),  # ranges
    ({"geometry__aperture_m": 0.003}, "geometry.aperture_m", "0.003"),  # < d: nothing passes
    ({"geometry__width_m": 0.021}, "geometry.width_m", "0.021"),
    ({"contact__damping_ratio": 1.5}, "contact.damping_ratio", "1.5"),
    ({"material__friction": -0.1}, "material.friction", "-0.1"),
    ({"numerics__precision": "float16"}, "numerics.precision", "'float16'"),
    ({"numerics__device": "gpu"}, "numerics.device", "'gpu'"),
    ({"numerics__dt_s": 1e-5, "numerics__dt_fraction": 0.1}, "numerics.dt_fraction", "0.1"),  # both
    ({"numerics__dt_s": 1.0}, "numerics.dt_s", "1.0"),  # above the critical step
    ({"scene__dim": 3}, "geometry.kind", "'silo2d'"),  # impossible combinations
    ({"geometry__kind": "wedge2d"}, "geometry.half_angle_deg", "missing"),
    ({"geometry__kind": "wedge2d", "geometry__half_angle_deg": 95.0}, "geometry.half_angle_deg", "95.0"),
    ({"geometry__half_angle_deg": 30.0}, "geometry.half_angle_deg", "30.0"),
    ({"geometry__depth_m": 0.05}, "geometry.depth_m", "0.05"),
    ({"geometry__fill_height_m": 0.1}, "geometry.fill_height_m", "0.1"),  # with count
    ({"particles__count": ...}, "particles.count", "missing"),
    (
        {"particles__distribution": {"kind": "uniform", "d_min_m": 0.001, "d_max_m": 0.002}},
        "particles.distribution",
        "{'kind'",
    ),
    (
        {
            "particles__diameter_m": ...,
            "particles__distribution": {"kind": "uniform", "d_min_m": 0.003, "d_max_m": 0.002},
        },
        "particles.distribution.d_max_m",
        "0.002",
    ),
    (
        {
            "particles__diameter_m": ...,
            "particles__distribution": {"kind": "discrete", "diameters_m": [0.002, 0.003], "fractions": [0.5, 0.6]},
        },
        "particles.distribution.fractions",
        "[0.5, 0.6]",
    ),
    (
        {
            "particles__diameter_m": ...,
            "particles__distribution": {
                "kind": "lognormal",
                "d_min_m": 0.002,
                "d_max_m": 0.003,
                "median_m": 0.004,
                "sigma": 0.2,
            },
        },
        "particles.distribution.median_m",
        "0.004",
    ),
    (
        {
            "particles__diameter_m": ...,
            "particles__distribution": {"kind": "uniform", "d_min_m": 0.002, "d_max_m": 0.003, "sigma": 0.2},
        },
        "particles.distribution.sigma",
        "0.2",
    ),
    ({"geometry__wall_material": "steel"}, "geometry.wall_material", "'steel'"),
    ({"material__walls": {"steel": {"frction": 0.2}}}, "material.walls.steel.frction", "0.2"),
    ({"contact__wall": {"kn_N_m": 0.0}}, "contact.wall.kn_N_m", "0.0"),
    ({"run__clog_timeout_s": 0.0}, "run.clog_timeout_s", "0.0"),
    ({"numerics__cpu_threads": -1}, "numerics.cpu_threads", "-1"),
    ({"numerics__cpu_threads": 1.5}, "numerics.cpu_threads", "1.5"),
    ({"numerics__graph_block": -2}, "numerics.graph_block", "-2"),
    ({"run__steady_batches": 1}, "run.steady_batches", "1"),
    ({"run__settle_ke_J": 1e-3, "run__settle_ke_ratio": 1e-4}, "run.settle_ke_ratio", "0.0001"),
    ({"output__mcap": {"streams": ["forces"]}}, "output.mcap.streams", "['forces']"),
    ({"output__mcap": {"every_steps": 10, "every_s": 0.1}}, "output.mcap.every_s", "0.1"),
    ({"output__mcap": {"every_steps": 0}}, "output.mcap.every_steps", "0"),
    ({"output__mcap": {"compression": "gzip"}}, "output.mcap.compression", "'gzip'"),
    ({"output__mcap": {"spawn": True}}, "output.mcap.spawn", "True"),  # rerun-only key
    ({"output__rerun": {"contact_top_fraction": 0.0}}, "output.rerun.contact_top_fraction", "0.0"),
    (
        {"output__rerun": {"roi_lo_m": [0.0, 0.0, 0.0], "roi_hi_m": [1.0, 1.0, 1.0]}},
        "output.rerun.roi_lo_m",
        "[0.0, 0.0, 0.0]",
    ),  # 3 numbers in a 2D scene
    ({"output__rerun": {"roi_lo_m": [0.0, 0.0]}}, "output.rerun.roi_hi_m", "missing"),
    ({"output__rerun": {"t_start_s": 1.0, "t_end_s": 0.5}}, "output.rerun.t_end_s", "0.5"),
    ({"output__mcap": {"chunk_size_bytes": 100}}, "output.mcap.chunk_size_bytes", "100"),
    ({"output__mcap": "yes"}, "output.mcap", "'yes'"),
    ({"output__rerun": {"connect": "http://host"}}, "output.rerun.connect", "'http://host'"),
    (
        {"output__rerun": {"spawn": True, "connect": "rerun+http://127.0.0.1:9876/proxy"}},
        "output.rerun.connect",
        "'rerun+http://127.0.0.1:9876/proxy'",
    ),
    ({"output__rerun": {"viewer_port": 70000}}, "output.rerun.viewer_port", "70000"),
    ({"geometry__vibration_amplitude_m": 1e-4}, "geometry.vibration_frequency_Hz", "missing"),
    ({"geometry__vibration_frequency_Hz": -5.0}, "geometry.vibration_frequency_Hz", "-5.0"),
]


@pytest.mark.parametrize(("patch", "key", "value"), BAD, ids=[b[1] for b in BAD])
def test_bad_input_message_names_key_and_value(patch, key, value):
    with pytest.raises(ConfigError) as ei:
        config_from_dict(make(**patch), source="scene.toml")
    msg = str(ei.value)
    assert msg.startswith("scene.toml: "), msg
    assert key in msg, msg
    assert value in msg, msg
    assert "allowed" in msg, msg  # every message says what is allowed
    assert ei.value.key.startswith(key.split(".")[0])


def test_dt_limit_is_named():
    cfg = config_from_dict(BASE)
    with pytest.raises(ConfigError, match=f"{cfg.critical_dt_s:.4g}"):
        config_from_dict(make(numerics__dt_s=1.01 * cfg.critical_dt_s, numerics__dt_fraction=...))
    ok = config_from_dict(make(numerics__dt_s=0.99 * cfg.critical_dt_s))
    assert ok.dt_s == 0.99 * cfg.critical_dt_s


def test_file_errors(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene\nname = 1\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="missing.toml: cannot read"):
        load_config(tmp_path / "missing.toml")
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(ConfigError, match="empty.toml: scene: missing required table"):
        load_config(empty)


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


# ---- overrides ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("numerics.dt_s=1e-5", "numerics.dt_s", 1e-5),
        ("particles.count = 42", "particles.count", 42),
        ("output.quiet=true", "output.quiet", True),
        ('scene.name="abc"', "scene.name", "abc"),
        ("output.dir=runs/x y", "output.dir", "runs/x y"),  # not TOML: a bare string
        ("numerics.device=cuda:0", "numerics.device", "cuda:0"),
        ("output.rerun.roi_lo_m=[0, 0.1]", "output.rerun.roi_lo_m", [0, 0.1]),
        ("output.mcap={every_s = 0.02}", "output.mcap", {"every_s": 0.02}),
    ],
)
def test_parse_override(text, key, value):
    k, v = parse_override(text)
    assert (k, v) == (key, value) and type(v) is type(value)


def test_overrides_applied_before_validation(tmp_path: Path):
    p = tmp_path / "s.toml"
    p.write_text(Path(CONFIGS[0]).read_text())
    cfg = load_config(
        default_config_path(), overrides=["geometry.aperture_m=0.03", "scene.seed=9", "output.mcap.every_steps=100"]
    )
    assert cfg.geometry.aperture_m == 0.03 and cfg.scene.seed == 9
    assert isinstance(cfg.output.mcap, McapConfig) and cfg.output.mcap.every_steps == 100
    assert cfg.output.mcap.every_s is None  # the default every_s gives way to every_steps


def test_override_of_exclusive_member_replaces_the_other():
    # the seed file sets dt_fraction; overriding dt_s replaces the time-step choice
    cfg = load_config(default_config_path(), overrides=["numerics.dt_s=1e-5"])
    assert cfg.numerics.dt_s == 1e-5 and cfg.numerics.dt_fraction is None and cfg.dt_s == 1e-5
    cfg = load_config(default_config_path(), overrides=["geometry.fill_height_m=0.1"])
    assert cfg.particles.count is None and cfg.fill_height_m == 0.1
    with pytest.raises(ConfigError, match="numerics.dt_fraction"):  # both by override: an error
        load_config(default_config_path(), overrides=["numerics.dt_s=1e-5", "numerics.dt_fraction=0.1"])


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("numerics.dtt=1e-5", "numerics.dtt"),
        ("nosuch.key=1", "nosuch.key"),
        ("numerics.dt_s.x=1", "numerics.dt_s.x"),
        ("output.mcap.spawn=true", "output.mcap.spawn"),
        ("geometry=1", "geometry"),
    ],
)
def test_bad_override_path_is_named(text, key):
    with pytest.raises(ConfigError) as ei:
        load_config(default_config_path(), overrides=[text])
    assert key in str(ei.value) and "override" in str(ei.value), str(ei.value)


def test_override_value_validated_like_the_file():
    with pytest.raises(ConfigError) as ei:
        load_config(default_config_path(), overrides=["geometry.aperture_m=-1"])
    assert "geometry.aperture_m" in str(ei.value) and "-1" in str(ei.value)
    with pytest.raises(ConfigError, match="override must look like"):
        parse_override("numerics.dt_s")


# ---- recorders ---------------------------------------------------------------------------


def test_recorder_switches():
    assert config_from_dict(make(output__mcap=False)).output.mcap is None
    cfg = config_from_dict(make(output__mcap=True, output__rerun=True))
    assert cfg.output.mcap == McapConfig() and cfg.output.rerun == RerunConfig()
    m = cfg.output.mcap
    assert m.streams == ("particles", "contacts", "scalars") and m.every_s == 0.01 and m.every_steps is None
    assert (m.t_start_s, m.t_end_s, m.contact_min_force_N, m.contact_top_fraction) == (0.0, None, 0.0, 1.0)
    assert (m.compression, m.chunk_size_bytes, m.foxglove, m.path) == ("zstd", 1 << 20, False, None)
    cfg = config_from_dict(
        make(
            output__rerun={
                "streams": ["scalars"],
                "every_steps": 5,
                "spawn": True,
                "roi_lo_m": [-0.05, 0],
                "roi_hi_m": [0.05, 0.1],
            }
        )
    )
    r = cfg.output.rerun
    assert r.streams == ("scalars",) and r.every_steps == 5 and r.every_s is None and r.spawn
    assert r.roi_lo_m == (-0.05, 0.0) and r.roi_hi_m == (0.05, 0.1)
    assert config_from_dict(config_to_dict(cfg)) == cfg


# ---- size distributions ------------------------------------------------------------------


@pytest.mark.parametrize(
    "dist",
    [
        {"kind": "uniform", "d_min_m": 0.4e-3, "d_max_m": 4e-3},
        {"kind": "lognormal", "d_min_m": 1e-3, "d_max_m": 4e-3, "median_m": 2e-3, "sigma": 0.4},
        {"kind": "discrete", "diameters_m": [1e-3, 2e-3, 3e-3], "fractions": [0.2, 0.5, 0.3]},
        {"kind": "discrete", "diameters_m": [1e-3, 2e-3, 3e-3], "fractions": [0.2, 0.5, 0.3], "basis": "volume"},
    ],
)
def test_distribution_moments_match_sampling(dist):
    cfg = config_from_dict(make(particles__diameter_m=..., particles__distribution=dist))
    s = cfg.particles.size
    d = sample_diameters(s, 200_000, make_rng(1, "t"), dim=2)
    assert d.min() >= s.d_min_m and d.max() <= s.d_max_m
    for k in (1, 2):
        x = d**k
        # 5 standard errors of the Monte Carlo mean
        assert s.moment(k, 2) == pytest.approx(x.mean(), abs=5 * x.std() / math.sqrt(x.size))


def test_volume_fractions_convert_to_number_fractions():
    cfg = config_from_dict(
        make(
            particles__diameter_m=...,
            particles__distribution={
                "kind": "discrete",
                "diameters_m": [1e-3, 2e-3],
                "fractions": [0.5, 0.5],
                "basis": "volume",
            },
        )
    )
    nf = np.array(cfg.particles.size.number_fractions(2))
    # equal areas of d and 2d discs: 4 small ones per large one
    assert nf == pytest.approx([0.8, 0.2], rel=1e-12)


def test_count_from_fill_height():
    cfg = config_from_dict(make(particles__count=..., geometry__fill_height_m=0.05))
    # N = phi * W * H / (pi d^2 / 4) with the default 2D phi = 0.8
    assert cfg.particle_count == round(0.8 * 0.1 * 0.05 / (math.pi * 0.004**2 / 4))
    assert cfg.geometry.packing_fraction == 0.8


def test_recorder_configs_build_the_writers_options():
    """Contract with warpdem.writers.options: the recorder dataclasses carry its field names."""
    options = pytest.importorskip("warpdem.writers.options")
    cfg = config_from_dict(
        make(
            output__mcap={"every_steps": 7, "compression": "lz4", "foxglove": True},
            output__rerun={"streams": ["contacts"], "spawn": True, "t_end_s": 2.0},
        )
    )
    m = options.McapOptions.from_config(cfg.output.mcap)
    r = options.RerunOptions.from_config(cfg.output.rerun)
    assert (m.every_steps, m.compression, m.foxglove) == (7, "lz4", True)
    assert (r.streams, r.spawn, r.t_end_s, r.every_s) == (("contacts",), True, 2.0, 0.01)
    cfg = config_from_dict(make(output__rerun={"connect": "rerun+http://10.0.0.2:9877/proxy", "viewer_port": 9877}))
    r = options.RerunOptions.from_config(cfg.output.rerun)
    assert (r.spawn, r.connect, r.viewer_port) == (False, "rerun+http://10.0.0.2:9877/proxy", 9877)
