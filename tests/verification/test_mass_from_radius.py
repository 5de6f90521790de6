"""Issue 8, change 98: 1/m and 1/I from the radius (``Features.mass_from_radius``; ``WARPDEM_MASS_FROM_RADIUS=1``,
opt-in until it has run on a GPU).

A scene has one density, so 1/m = c_m / r^2 and 1/I = c_i / r^4 for discs (c_m / r^3, c_i / r^5 for spheres). With
the feature the scatter pass and integrate compute them from the radius they load anyway, instead of loading
inv_m (and inv_i). With it the arrays are filled by the same operations in the same order
(``scene.inverse_mass_inertia``), so a run with it is, to the bit, the run without it whose arrays are filled so
(``Simulation._radius_formula``). Without it (the default) the arrays hold 1/m and 1/I of the float64 masses,
rounded once, as before change 98: an ulp or so from the formula's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import assert_same_silo_run
from tests.verification.test_queued_output import _silo
from warpdem.bench import build
from warpdem.engine.scene import inverse_mass_inertia

pytestmark = pytest.mark.filterwarnings("ignore:max overlap")


def _bench(device, monkeypatch, on: str, dim: int, precision: str, perturb: float = 1.0, formula: bool = True):
    from warpdem.engine import Simulation

    monkeypatch.setenv("WARPDEM_MASS_FROM_RADIUS", on)
    monkeypatch.setattr(Simulation, "_radius_formula", formula)
    sim = build(dim, 1500 if dim == 2 else 2000, device, precision, rebuild_every=20, deterministic=device != "cpu")
    assert isinstance(sim, Simulation) and sim.features.mass_from_radius == (on == "1")
    if perturb != 1.0:  # (the kernels' c_m off by a factor: the arrays no longer agree with them)
        sim._mass_c = (sim._mass_c[0] * perturb, sim._mass_c[1] * perturb)
    sim.advance(200, store=True)
    return sim


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_bench_step_is_the_same_to_the_bit(device, monkeypatch, dim, precision):
    """The bench packing (friction, damping, the books, a rebuild every 20 steps), 200 steps: the same positions,
    velocities, spins and diagnostics with the masses computed as loaded (the arrays filled by the formula). The
    default arrays (1/m of the float64 mass) give the same packing to within what the masses' ulp grows to."""
    a = _bench(device, monkeypatch, "0", dim, precision)
    b = _bench(device, monkeypatch, "1", dim, precision)
    np.testing.assert_array_equal(b.positions(), a.positions())
    np.testing.assert_array_equal(b.velocities(), a.velocities())
    np.testing.assert_array_equal(b.w.numpy()[: b.n], a.w.numpy()[: a.n])
    assert b.diagnostics() == a.diagnostics()
    assert a.n == b.n > 1000
    c = _bench(device, monkeypatch, "0", dim, precision, formula=False)
    assert not c.features.mass_from_radius
    # (1/m, 1/I an ulp apart, grown by the packing's contacts over 200 steps: measured on the CPU at most 1.6e-6 r
    # in float32 (3D) and 1.2e-14 r in float64; bounds 10x that and 100x)
    r = float(c.rad.numpy()[0])
    tol = 2e-5 if precision == "float32" else 1e-12
    np.testing.assert_allclose(c.positions(), b.positions(), rtol=0, atol=tol * r)


def test_the_comparison_sees_a_mass_off_by_one_part_in_a_million(device, monkeypatch):
    """The test above can fail: with the kernels' c_m off by 1e-6 (1/m and 1/I in the kernels 1e-6 from the arrays'),
    200 steps of the float64 bench end elsewhere."""
    a = _bench(device, monkeypatch, "1", 2, "float64")
    b = _bench(device, monkeypatch, "1", 2, "float64", perturb=1.0 + 1e-6)
    assert not np.array_equal(b.velocities(), a.velocities())


def test_the_silo_with_grains_put_back_is_the_same_run(device, monkeypatch):
    """The change-33 silo (grains leaving, with their radii negated for one force pass, and ten put back by
    add_particles, whose 1/m and 1/I are filled by the same formula): the same outputs and the same run."""
    from warpdem.engine import Simulation

    monkeypatch.setattr(Simulation, "_radius_formula", True)
    runs = []
    for on in ("0", "1"):
        monkeypatch.setenv("WARPDEM_MASS_FROM_RADIUS", on)
        runs.append(_silo(device, queue_output=True, precision="float32"))
    (a, da), (b, db) = runs
    assert b.features.mass_from_radius and not a.features.mass_from_radius
    assert db == da
    assert_same_silo_run(a, b, 80 * 37)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_coefficients_give_the_scene_masses(dim):
    """c_m / r^d and c_i / r^(d+2) are 1/m and 1/I of the scene (rho pi r^2 t and m r^2 / 2 for a disc, 4/3 pi rho
    r^3 and 2/5 m r^2 for a sphere): in float64 within a few ulp (four roundings each way)."""
    from warpdem.engine import LinearContact, Scene
    from warpdem.walls import Domain

    r = np.geomspace(1e-4, 1e-2, 9)
    sc = Scene(dim=dim, radius=r, density=2580.0, contact=LinearContact(kn=1e5), thickness=0.003,
               domain=Domain(lo=[-1.0] * dim, hi=[1.0] * dim))
    im, ii = inverse_mass_inertia(dim, r, *sc.inverse_mass_coefficients())
    np.testing.assert_allclose(im, 1.0 / sc.mass, rtol=8 * np.finfo(float).eps)
    np.testing.assert_allclose(ii, 1.0 / sc.inertia, rtol=8 * np.finfo(float).eps)
    cm, ci = sc.inverse_mass_coefficients()
    assert math.isclose(ci / cm, 2.0 if dim == 2 else 2.5)
