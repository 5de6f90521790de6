"""Contact laws as small ``@wp.func`` building blocks.

Each law is built for one (dimension, scalar type, feature set) by :func:`make_laws`
(Warp needs concrete types; literals are written ``scalar(0.5)`` so the same source
compiles for float32 and float64). Kernels only gather inputs, call these laws and
scatter the results; a new law (Hertz-Mindlin, rolling resistance) is a new function
selected at codegen by ``wp.static``, not a rewrite of the kernels.

Dashpot time discretisation (compiled in only when a scene has damping, ``damping``).
The integrator is a leapfrog: the force at x_{n+1} is applied over the kick window
[t_{n+1/2}, t_{n+3/2}]. Two first-order errors of a naive dashpot (both O(zeta omega0 dt)
in the restitution and the contact duration) are removed:

(a) velocity: the dashpot sees an estimate of v_{n+1}, not the half-step v_{n+1/2}:
    v~_{n+1} = v_{n+1/2} + dt/2 a_n (spin likewise where the tangential dashpot needs it),
    computed by ``integrate`` from the acceleration it already reads, stored in one
    per-particle array. Its error is dt/2 (a_{n+1} - a_n) = O(dt^2), so the dashpot force
    is second-order accurate. Unclipped linear contacts (``Features.dashpot3``) use the
    third-order estimate v~_{n+1} = v_{n+1/2} + dt/2 a_n + 3/8 dt (a_n - a_{n-1}) (a_{n-1}
    kept per particle): there the tensile dashpot force at separation makes the restitution
    sensitive to the estimate, and it brings e at zeta = 0.7, t_c/50 from 7.5e-3 to 1.3e-3.
    It costs 40 % of the damped stable step (0.39 vs 0.64 at zeta = 0.7, checked by
    ``Scene.damped_time_step_limit``), which is why clipped contacts (the default; errors
    <= 1.9e-3 already, and a dense packing at zeta = 0.9, dt_fraction 0.2 would no longer
    settle) keep the second-order estimate.
    (``vrel_d`` below; ``vrel`` stays v_{n+1/2}: it drives the tangential spring, which
    must move with the drift x_{n+1} - x_n = dt v_{n+1/2}, and it books the work.)
    Being explicit, the estimate lowers the stable step of a damped mode:
    omega0 dt <= :func:`stable_omega_dt` (zeta) (2 undamped, 0.64 at zeta = 0.7; the dashpot
    at v_{n+1/2} had 1.04), checked by
    the Simulation (``Scene.damped_time_step_limit``); the default omega0 dt is 0.1.
(b) onset and separation: the dashpot force jumps (0 <-> c |vn|) where the overlap
    crosses zero, at a random phase inside the step. With the overlap extrapolated
    linearly over the window, delta(t) = delta - vn_d (t - t_{n+1}), the contact exists
    for the fraction f = clamp((delta / |vn_d| + dt/2) / dt, 0, 1) of it; the dashpot
    (normal and tangential) is scaled by f. f < 1 only where |delta| < |vn_d| dt/2: the
    last step before an overlap forms or first one after it ends (``linear_window``:
    dashpot only, no spring, no history) and the first/last step with overlap. The
    window's dashpot impulse is then exact to O(dt^2) per event instead of O(dt).
The spring needs neither (its force is continuous at onset; leapfrog is second order for
it), nor does the clipped force at t_e (it goes to zero continuously). Net effect: the
whole scheme is second order in dt for every zeta; measured at dt = t_c/50 (worst single
impact, tests/verification/test_normal_impact.py): clipped e within 1.9e-3 and t_o within
1.0e-3 for zeta <= 0.8 (were 5.3e-2, 1.3e-2); unclipped (third-order estimate) e within
2.8e-4 for zeta <= 0.5 and 1.3e-3 at zeta = 0.7 (were 8.9e-2, 0.19 with the naive dashpot),
t_c within 2.1e-4.
The energy books are unaffected by the choice: they take the work of the force actually
applied at the step-centred velocity.

Sign conventions (all laws): ``n`` is the unit contact normal pointing from body j to
body i; ``delta > 0`` is the overlap [m]; ``vn = dot(v_rel, n)`` with
``v_rel = v_contact_i - v_contact_j`` (so ``vn < 0`` while approaching); forces are the
forces ON body i [N].
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp


@functools.lru_cache(maxsize=256)
def stable_omega_dt(zeta: float, order: int = 2) -> float:
    """Largest omega0 dt for which the leapfrog with this module's dashpot scheme is stable on
    one spring-dashpot mode of damping ratio ``zeta`` (omega0 = sqrt(k/m_eff)): the spectral
    radius of the step's amplification matrix on (x, v_{n-1/2}, a_n) stays <= 1.
    2 for zeta = 0 (the undamped leapfrog); 1.64, 1.13, 0.83, 0.64, 0.52 at zeta = 0.1, 0.3,
    0.5, 0.7, 0.9 (the price of the explicit velocity estimate; the default
    dt = 0.05 * 2/omega_max is omega0 dt <= 0.1).
    ``order = 3``: the third-order estimate v~_{n+1} = v_{n+1/2} + dt/2 a_n + 3/8 dt (a_n - a_{n-1})
    used for unclipped linear contacts (state (x, v_{n-1/2}, a_n, a_{n-1})): 0.39 at zeta = 0.7."""
    if zeta <= 0.0:
        return 2.0

    def radius(w: float) -> float:
        k, c = w * w, 2.0 * zeta * w
        m = 3 if order == 2 else 4
        a = np.zeros((m, m))  # units dt = 1; rows: x_{n+1}, v_{n+1/2}, a_{n+1} (, a_n)
        a[1, :3] = (0.0, 1.0, 1.0)  # v_{n+1/2} = v_{n-1/2} + dt a_n
        a[0, :3] = (1.0, 1.0, 1.0)  # x_{n+1} = x_n + dt v_{n+1/2}
        vd = np.zeros(m)
        vd[:3] = (0.0, 1.0, 1.5)  # v~_{n+1} = v_{n+1/2} + dt/2 a_n
        if order == 3:
            vd[2] += 0.375  # + 3/8 dt (a_n - a_{n-1})
            vd[3] = -0.375
            a[3, 2] = 1.0  # a_{n-1} <- a_n
        a[2] = -k * a[0] - c * vd  # a_{n+1} = -omega0^2 x_{n+1} - 2 zeta omega0 v~_{n+1}
        return float(np.max(np.abs(np.linalg.eigvals(a))))

    lo, hi = 0.0, 2.0
    for w in np.linspace(0.01, 2.0, 200):  # first unstable point on a grid, then bisect
        if radius(float(w)) > 1.0 + 1e-9:
            hi = float(w)
            break
        lo = float(w)
    else:
        return 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) <= 1.0 + 1e-9 else (lo, mid)
    return lo


def _hertz_impact(gamma: float, clip: bool, h: float = 1e-3) -> tuple[float, float]:
    """Restitution and duration of the dimensionless damped Hertz impact
    x'' = -x^{3/2} - gamma x^{1/4} x', x(0) = 0, x'(0) = 1 (RK4, step h, the end interpolated
    linearly inside the last step). The contact ends where the force x^{3/2} + gamma x^{1/4} x'
    reaches zero (``clip``) or where the overlap x does. Returns (e, duration); the duration is in
    units of T = (m* v0^2 / k)^{2/5} / v0 with k = 4/3 E* sqrt(R*) (undamped: 3.2181, i.e. Hertz's
    t_c = 2.868 (m*^2 / (R* E*^2 v0))^{1/5}). Accuracy at h = 1e-3: e to ~1e-5 (h^2 convergence
    measured against h = 2.5e-5)."""

    def acc(x: float, v: float) -> float:
        xp = x if x > 0.0 else 0.0
        return -(xp * math.sqrt(xp)) - gamma * math.sqrt(math.sqrt(xp)) * v

    x, v, t = 0.0, 1.0, 0.0
    while t < 1e3:
        k1v = acc(x, v)
        k2x, k2v = v + 0.5 * h * k1v, acc(x + 0.5 * h * v, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
        xn = x + h / 6.0 * (v + 2.0 * k2x + 2.0 * k3x + k4x)
        vn = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        g0, g1 = (-acc(x, v), -acc(xn, vn)) if clip else (x, xn)
        if vn < 0.0 and g1 <= 0.0:
            s = g0 / (g0 - g1) if g0 != g1 else 1.0
            return -(v + s * (vn - v)), t + s * h
        x, v, t = xn, vn, t + h
    return 0.0, math.inf  # pragma: no cover - overdamped beyond any requested e


@functools.lru_cache(maxsize=256)
def hertz_damping_factor(restitution: float, clip: bool = True) -> float:
    """The damping factor gamma of the Hertz normal law with the dashpot of Tsuji et al. (1992),
    F_n = k delta^{3/2} - gamma sqrt(m* k) delta^{1/4} v_n (k = 4/3 E* sqrt(R*)), that delivers the
    restitution coefficient ``restitution`` in (0, 1] (0 for e = 1).

    With this form e depends on gamma only, not on the impact speed (scaling the overlap by
    (m* v0^2/k)^{2/5} removes v0, m*, k; Antypov & Elliott 2011, EPL). gamma is found
    by solving the dimensionless impact (:func:`_hertz_impact`) for the given clipping
    convention: with ``clip`` the force is clipped at zero and the contact ends there (the engine
    default), else it ends at zero overlap. Bracketed regula falsi (Illinois) to
    |e(gamma) - e| < 1e-7. For the unclipped law the exact result of Antypov & Elliott is
    gamma = sqrt(5) beta, beta = -ln e / sqrt(ln^2 e + pi^2) (the "2 sqrt(5/6) beta sqrt(S_n m*)"
    dashpot of EDEM/LIGGGHTS); the solver reproduces it to 3e-6 (an independent check, in
    tests/verification/test_hertz_impact.py). With the force clipped at zero that closed form is
    wrong (requested 0.3 delivers 0.397, 0.5 delivers 0.550): the clipped contact ends before
    the overlap closes and needs more damping (gamma 1.112 vs 0.800 at e = 0.3)."""
    e = float(restitution)
    if not (math.isfinite(e) and 0.0 < e <= 1.0):
        raise ValueError(f"restitution must be in (0, 1], got {restitution!r}")
    if e == 1.0:
        return 0.0
    lo, f_lo = 0.0, 1.0 - e
    hi = 1.0
    f_hi = _hertz_impact(hi, clip)[0] - e
    while f_hi > 0.0:
        lo, f_lo = hi, f_hi
        hi *= 2.0
        f_hi = _hertz_impact(hi, clip)[0] - e
    side = 0
    mid = hi
    for _ in range(60):
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f_mid = _hertz_impact(mid, clip)[0] - e
        if abs(f_mid) < 1e-7:
            break
        if f_mid > 0.0:
            lo, f_lo = mid, f_mid
            if side == 1:
                f_hi *= 0.5
            side = 1
        else:
            hi, f_hi = mid, f_mid
            if side == -1:
                f_lo *= 0.5
            side = -1
    return mid


@functools.cache
def make_laws(
    dim: int,
    scalar: type,
    clip_normal: bool,
    friction: bool = False,
    tangential_damping: bool = False,
    damping: bool = False,
    hertz: bool = False,
    local_damping: bool = False,
    rolling: bool = False,
    epsd: bool = False,
    work_books: bool = True,
) -> SimpleNamespace:
    """Build the contact-law functions for one dimension, scalar type and feature set.

    Returns a namespace with ``damping_coefficient``, ``linear_normal``,
    ``rotate_history``, ``linear_tangential``, the whole-contact law ``linear_response``
    (what the force kernel calls for pair and wall contacts alike) and the
    dimension-specific kinematics ``spin_velocity`` (omega x r) and ``moment`` (r x F).
    ``friction``/``tangential_damping`` compile the tangential terms in or out;
    ``damping`` (any dashpot in the scene) compiles in the dashpot scheme of the module
    doc (``window_fraction``, ``linear_window``, the v~_{n+1} input of the response).
    ``hertz`` adds the Hertz-Mindlin law ``hertz_response`` (same signature and returns as
    ``linear_response``; the kernel then calls it instead) and ``hertz_release_energy``.
    ``local_damping`` adds Cundall's local damping ``local_damping_force``/``local_damping_torque``;
    ``rolling`` the constant-torque rolling resistance ``rolling_torque``, with ``epsd`` the
    elastic-plastic spring-dashpot one, ``epsd_torque``.
    ``work_books=False`` leaves the dissipative forces' work out of the responses' books: ``ed`` is 0
    and ``ef`` holds only the tangential spring's energy change, for kernels whose ``integrate`` books
    that work whole from each particle's summed dissipative forces and velocities (the pair sum
    F_d . (v_i - v_j) is the particle sum F_d,i . v_i; issue 8, change 64).
    """
    vec = wp.types.vector(dim, scalar)

    @wp.func
    def damping_coefficient(zeta: scalar, k: scalar, m_eff: scalar):
        """Viscous coefficient c = 2 zeta sqrt(k m_eff) [N s/m] of a spring-dashpot of ratio zeta."""
        return scalar(2.0) * zeta * wp.sqrt(k * m_eff)

    @wp.func
    def linear_normal(delta: scalar, vn: scalar, kn: scalar, cn: scalar):
        """Linear spring-dashpot normal force F_n = kn delta - cn vn [N] (along n).

        With ``clip_normal`` (compiled in) the force is clipped at zero: no attraction
        as the contact opens, so the delivered restitution is higher than the unclipped
        closed form e = exp(-pi zeta / sqrt(1 - zeta^2)).
        """
        fn = kn * delta - cn * vn
        if wp.static(clip_normal):
            fn = wp.max(fn, scalar(0.0))
        return fn

    if dim == 2:

        @wp.func
        def rotate_history(xi: vec, n: vec):
            """Keep the tangential spring in the current contact plane as the contact turns:
            project ``xi`` onto the plane normal to ``n`` and restore its length.

            In 2D the plane is the line of the unit tangent t = (-n_y, n_x), so the projection restored to
            |xi| is sign(xi . t) |xi| t: one square root and no division (the general form below takes two
            and a division; the two agree to rounding; issue 8, change 66)."""
            t = vec(-n[1], n[0])
            s = wp.dot(xi, t)
            out = vec()
            if s != scalar(0.0):
                lx = wp.length(xi)
                if s < scalar(0.0):
                    lx = -lx
                out = lx * t
            return out

    else:

        @wp.func
        def rotate_history(xi: vec, n: vec):
            """Keep the tangential spring in the current contact plane as the contact turns:
            project ``xi`` onto the plane normal to ``n`` and restore its length."""
            proj = xi - wp.dot(xi, n) * n
            lp = wp.length(proj)
            out = proj
            if lp > scalar(0.0):
                out = proj * (wp.length(xi) / lp)
            return out

    @wp.func
    def linear_tangential(xi: vec, vt: vec, kt: scalar, ct: scalar, mu: scalar, fn: scalar):
        """Linear tangential spring with history and Coulomb cap (Cundall & Strack 1979).

        ``xi`` is the tangential spring elongation [m] already incremented by vt dt;
        trial force F_t = -kt xi - ct vt; if |F_t| > mu |F_n| the force is scaled to the cap
        and the spring is reset so that -kt xi - ct vt equals the capped force.
        Returns (F_t [N], new xi [m]).
        """
        ft = -kt * xi - ct * vt
        cap = mu * wp.abs(fn)
        lft2 = wp.dot(ft, ft)
        xi_new = xi
        if lft2 > cap * cap:  # (squares: the sticking contact takes no square root; change 66)
            lft = wp.sqrt(lft2)
            if lft > scalar(0.0):
                ft = ft * (cap / lft)
            xi_new = -(ft + ct * vt) / kt
        return ft, xi_new

    if dim == 2:

        @wp.func
        def spin_velocity(w: scalar, r: vec):
            """Velocity omega x r of a point at branch vector r on a disc spinning at w [rad/s] about z."""
            return vec(-w * r[1], w * r[0])

        @wp.func
        def moment(r: vec, f: vec):
            """z-moment r x F [N m] of force F applied at branch vector r."""
            return r[0] * f[1] - r[1] * f[0]

    else:

        @wp.func
        def spin_velocity(w: vec, r: vec):
            """Velocity omega x r [m/s]."""
            return wp.cross(w, r)

        @wp.func
        def moment(r: vec, f: vec):
            """Moment r x F [N m]."""
            return wp.cross(r, f)

    @wp.func
    def window_fraction(delta: scalar, vn_d: scalar, dt: scalar):
        """Fraction of the kick window [t - dt/2, t + dt/2] during which the linearly
        extrapolated overlap delta - vn_d (t' - t) is positive:
        clamp((delta/|vn_d| + dt/2)/dt, 0, 1) (1 unless |delta| < |vn_d| dt/2)."""
        s = wp.abs(vn_d) * dt * scalar(0.5)
        frac = scalar(1.0)
        if delta < s:
            frac = scalar(0.0)
            if delta > -s:
                frac = (delta + s) / (scalar(2.0) * s)
        return frac

    @wp.func
    def window_possible(dist: scalar, rsum: scalar, dv: vec, dt: scalar):
        """False only where the kick window is closed for every normal (``window_fraction`` and the Hertz
        ``quarter_mean`` are 0): the gap ``dist - rsum`` > 0 is at least |dv| dt/2, the largest |vn_d| dt/2
        (|vn_d| = |dv . n| <= |dv|), with a margin of 1e-4 on the squares, far above the rounding of vn_d (the
        gap is the negated delta the window laws get, to the bit). A pre-test without a division: the pass
        then skips the normal and the window law for the separated pairs of the list (CPU 2D 12k scatter:
        issue 8, change 59). Inputs: centre distance and radius sum [m], v~ difference [m/s], dt [s]."""
        gap = dist - rsum
        return gap <= scalar(0.0) or scalar(4.0) * gap * gap < wp.dot(dv, dv) * dt * dt * scalar(1.0001)

    @wp.func
    def linear_window(delta: scalar, vn: scalar, vn_d: scalar, kn: scalar, zn: scalar, m_eff: scalar, dt: scalar):
        """Dashpot of a contact that is not overlapping at this step (``delta <= 0``) but
        whose overlap forms or ends inside the kick window (scheme (b) of the module doc):
        F_n = -f c_n vn_d (clipped at zero: only the approach side pushes), no spring, no
        tangential force. ``vn``: v_{n+1/2} normal velocity (books), ``vn_d``: v~_{n+1}.
        Returns (F_n [N] along n, its half of the damping book [J, float64])."""
        frac = window_fraction(delta, vn_d, dt)
        fn = scalar(0.0)
        if frac > scalar(0.0):
            fn = linear_normal(scalar(0.0), vn_d, kn, frac * damping_coefficient(zn, kn, m_eff))
        return fn, wp.float64(-fn * vn * scalar(0.5) * dt)

    @wp.func
    def linear_response(
        delta: scalar,
        nrm: vec,
        vrel: vec,
        vrel_d: vec,
        hist: vec,
        kn: scalar,
        kt: scalar,
        zn: scalar,
        zt: scalar,
        mu: scalar,
        m_eff: scalar,
        r_eff: scalar,
        dt: scalar,
    ):
        """The linear spring-dashpot contact (normal, tangential history, Coulomb cap) and
        its dissipation books, for one contact with overlap ``delta > 0`` [m].

        Inputs: unit normal ``nrm`` (from the other body to this one); ``vrel``: relative
        contact-point velocity at the half step v_{n+1/2} [m/s] (spin included with
        friction): tangential spring increment and books; ``vrel_d``: the same at the
        estimate v~_{n+1} (with ``damping``; read only by the dashpots); ``hist``:
        tangential spring before this step [m]; law parameters kn, kt
        [N/m], zn, zt (damping ratios), mu; ``m_eff`` [kg]; ``r_eff`` [m] (effective radius,
        unused by the linear law; curvature-dependent laws such as Hertz need it); ``dt`` [s].

        Returns ``(fn, ft, hist_new, fnd, ed, ef, e_el)``: normal force magnitude along
        ``nrm`` [N], tangential force [N], new tangential spring [m], the dissipative part of
        fn (fn - kn delta: dashpot and clipped spring) [N], this contact's halves of the
        damping and friction books at v_{n+1/2} (-fnd vn dt/2; -ft.vt dt/2 minus the change
        of the tangential spring energy) [J, float64] and its elastic energy [J].
        """
        vn = wp.dot(vrel, nrm)
        cn = damping_coefficient(zn, kn, m_eff)
        vn_d = vn
        frac = scalar(1.0)
        if wp.static(damping):
            vn_d = wp.dot(vrel_d, nrm)
            frac = window_fraction(delta, vn_d, dt)
            cn = frac * cn
        fn = linear_normal(delta, vn_d, kn, cn)
        fnd = fn - kn * delta
        ed = wp.float64(0.0)
        if wp.static(work_books):
            ed = wp.float64(-fnd * vn * scalar(0.5) * dt)
        ft = vec()
        h = hist
        ef = wp.float64(0.0)
        e_el = scalar(0.5) * kn * delta * delta
        if wp.static(friction):
            vt = vrel - vn * nrm
            h = rotate_history(hist, nrm) + vt * dt
            ct = scalar(0.0)
            vt_d = vt
            if wp.static(tangential_damping):
                ct = frac * damping_coefficient(zt, kt, m_eff)
                vt_d = vrel_d - vn_d * nrm
            ft, h = linear_tangential(h, vt_d, kt, ct, mu, fn)
            if wp.static(work_books):
                ef = wp.float64(
                    -wp.dot(ft, vt) * scalar(0.5) * dt - scalar(0.5) * kt * (wp.dot(h, h) - wp.dot(hist, hist))
                )
            else:
                ef = wp.float64(-scalar(0.5) * kt * (wp.dot(h, h) - wp.dot(hist, hist)))
            e_el += scalar(0.5) * kt * wp.dot(h, h)
        return fn, ft, h, fnd, ed, ef, e_el

    @wp.func
    def linear_normal_energy(delta: scalar, kn: scalar, r_eff: scalar):
        """Elastic energy kn delta^2 / 2 [J] of a linear normal spring at overlap ``delta`` [m] (``r_eff`` unused:
        the signature of ``hertz_normal_energy``)."""
        return scalar(0.5) * kn * delta * delta

    hertz_response = hertz_release_energy = hertz_window = hertz_normal_energy = None
    if hertz:

        @wp.func
        def quarter_mean(delta: scalar, vn_d: scalar, dt: scalar):
            """Mean of max(delta(t), 0)^{1/4} over the kick window, delta(t) = delta - vn_d (t - t_{n+1})
            (scheme (b) of the module doc for the Hertz dashpot, whose delta^{1/4} rises steeply at
            onset: the point value there makes the restitution error first order in dt). With
            u = |vn_d| dt/2: (hi^{5/4} - lo^{5/4}) / (2.5 u), hi = delta + u, lo = max(delta - u, 0),
            near zero; delta^{1/4} (1 - (u/delta)^2/32) (its series, no cancellation) for delta > 5 u."""
            u = wp.abs(vn_d) * dt * scalar(0.5)
            out = scalar(0.0)
            if delta > scalar(5.0) * u:
                r = u / delta
                out = wp.sqrt(wp.sqrt(delta)) * (scalar(1.0) - r * r / scalar(32.0))
            elif delta + u > scalar(0.0):
                hi = delta + u
                lo = wp.max(delta - u, scalar(0.0))
                out = (hi * wp.sqrt(wp.sqrt(hi)) - lo * wp.sqrt(wp.sqrt(lo))) / (scalar(2.5) * u)
            return out

        @wp.func
        def hertz_window(
            delta: scalar, vn: scalar, vn_d: scalar, es: scalar, gam: scalar, m_eff: scalar, r_eff: scalar,
            dt: scalar
        ):
            """Dashpot share of a Hertz contact not overlapping at this step (``delta <= 0``) whose
            overlap forms or ends inside the kick window: F_n = -gamma sqrt(m* 4/3 E* sqrt(R*))
            <delta^{1/4}> vn_d, clipped at zero (as ``linear_window``). Returns (F_n [N], its half of
            the damping book [J, float64])."""
            fn = -gam * wp.sqrt(m_eff * scalar(4.0 / 3.0) * es * wp.sqrt(r_eff)) * quarter_mean(delta, vn_d, dt) * vn_d
            fn = wp.max(fn, scalar(0.0))
            return fn, wp.float64(-fn * vn * scalar(0.5) * dt)

        @wp.func
        def hertz_response(
            delta: scalar,
            nrm: vec,
            vrel: vec,
            vrel_d: vec,
            hist: vec,
            es: scalar,
            gs: scalar,
            gam: scalar,
            zt: scalar,
            mu: scalar,
            m_eff: scalar,
            r_eff: scalar,
            dt: scalar,
        ):
            """Hertz-Mindlin contact (no-slip Mindlin stiffness with history and Coulomb cap) and its
            books, for one contact with overlap ``delta > 0`` [m]; the arguments and returns are those
            of ``linear_response`` with the stiffness slots holding material constants:

            ``es`` = E* [Pa], ``gs`` = G* [Pa] (mixing rules in :class:`warpdem.engine.scene.HertzContact`),
            ``gam`` = damping factor gamma (:func:`hertz_damping_factor` of the requested restitution),
            ``zt`` = tangential damping ratio, ``r_eff`` = R* [m], ``m_eff`` = m* [kg].

            Normal (Hertz 1882; dashpot of Tsuji, Tanaka & Ishida 1992):
            F_n = k delta^{3/2} - gamma sqrt(m* k) delta^{1/4} v_n, k = 4/3 E* sqrt(R*)
            (clipped at zero with ``clip_normal``); elastic energy 2/5 k delta^{5/2}. The dashpot
            vanishes at zero overlap, so no onset window is needed; with damping it sees v~_{n+1}.
            Tangential (Mindlin 1949, no-slip): k_t = 8 G* sqrt(R* delta), F_t = -k_t xi - c_t v_t,
            c_t = 2 zt sqrt(k_t m*), capped at mu |F_n| (spring reset as in the linear law); spring
            energy k_t |xi|^2 / 2. Because k_t changes with the overlap the spring energy changes at
            constant xi too: the friction book takes the whole change,
            k_t |xi|^2/2 - k_t,old |xi_old|^2/2 with k_t,old at delta_old = delta + v_n dt (the overlap
            at the previous step; exact to O(dt^2)), so the energy balance closes (that term is the
            known non-conservative part of the simple Mindlin model, small next to sliding)."""
            vn = wp.dot(vrel, nrm)
            vn_d = vn
            if wp.static(damping):
                vn_d = wp.dot(vrel_d, nrm)
            sq = wp.sqrt(r_eff * delta)  # sqrt(R* delta)
            fel = scalar(4.0 / 3.0) * es * sq * delta  # k delta^{3/2}
            # gamma sqrt(m* k) delta^{1/4}; with damping delta^{1/4} is its mean over the kick window
            cn = gam * wp.sqrt(m_eff * scalar(4.0 / 3.0) * es * sq)
            if wp.static(damping):
                cn = gam * wp.sqrt(m_eff * scalar(4.0 / 3.0) * es * wp.sqrt(r_eff)) * quarter_mean(delta, vn_d, dt)
            fn = fel - cn * vn_d
            if wp.static(clip_normal):
                fn = wp.max(fn, scalar(0.0))
            fnd = fn - fel
            ed = wp.float64(0.0)
            if wp.static(work_books):
                ed = wp.float64(-fnd * vn * scalar(0.5) * dt)
            ft = vec()
            h = hist
            ef = wp.float64(0.0)
            e_el = scalar(0.4) * fel * delta
            if wp.static(friction):
                kt = scalar(8.0) * gs * sq
                vt = vrel - vn * nrm
                h = rotate_history(hist, nrm) + vt * dt
                ct = scalar(0.0)
                vt_d = vt
                if wp.static(tangential_damping):
                    ct = scalar(2.0) * zt * wp.sqrt(kt * m_eff)
                    vt_d = vrel_d - vn_d * nrm
                ft, h = linear_tangential(h, vt_d, kt, ct, mu, fn)
                kt_old = scalar(8.0) * gs * wp.sqrt(r_eff * wp.max(delta + vn * dt, scalar(0.0)))
                if wp.static(work_books):
                    ef = wp.float64(
                        -wp.dot(ft, vt) * scalar(0.5) * dt
                        - scalar(0.5) * (kt * wp.dot(h, h) - kt_old * wp.dot(hist, hist))
                    )
                else:
                    ef = wp.float64(-scalar(0.5) * (kt * wp.dot(h, h) - kt_old * wp.dot(hist, hist)))
                e_el += scalar(0.5) * kt * wp.dot(h, h)
            return fn, ft, h, fnd, ed, ef, e_el

        @wp.func
        def hertz_normal_energy(delta: scalar, es: scalar, r_eff: scalar):
            """Elastic energy 2/5 k delta^{5/2} [J] of a Hertz contact at overlap ``delta`` [m], k = 4/3 E* sqrt(R*)
            (``es`` = E* [Pa], ``r_eff`` = R* [m]): the ``e_el`` of ``hertz_response`` without the tangential spring."""
            return scalar(0.4) * scalar(4.0 / 3.0) * es * wp.sqrt(r_eff * delta) * delta * delta

        @wp.func
        def hertz_release_energy(h0: vec, gs: scalar, delta: scalar, vn: scalar, r_eff: scalar, dt: scalar):
            """Spring energy k_t |xi|^2 / 2 [J] of a Mindlin spring ``h0`` whose contact has just ended
            (``delta <= 0`` now), with k_t at the previous step's overlap delta + v_n dt."""
            kt = scalar(8.0) * gs * wp.sqrt(r_eff * wp.max(delta + vn * dt, scalar(0.0)))
            return scalar(0.5) * kt * wp.dot(h0, h0)

    local_damping_force = local_damping_torque = None
    if local_damping:

        @wp.func
        def sign0(x: scalar):
            """-1, 0, 1 (zero at rest: no damping force on a particle that does not move)."""
            out = scalar(0.0)
            if x > scalar(0.0):
                out = scalar(1.0)
            elif x < scalar(0.0):
                out = scalar(-1.0)
            return out

        @wp.func
        def local_damping_force(f: vec, v: vec, alpha: scalar):
            """Cundall's local non-viscous damping (Cundall 1987; PFC "damp local"):
            F_d[a] = -alpha |F[a]| sign(v[a]) per component a, F the particle's unbalanced force
            (contacts + gravity) [N], v its velocity v_{n-1/2} [m/s], alpha in [0, 1). Returns F_d [N].
            For a linear oscillator it removes the fraction 1 - ((1 - alpha)/(1 + alpha))^2 of the
            energy per cycle: the amplitude ratio per half cycle is sqrt((1 - alpha)/(1 + alpha))
            (the force is (1 - alpha) F while |v| grows, (1 + alpha) F while it falls)."""
            out = vec()
            for a in range(wp.static(dim)):
                out[a] = -alpha * wp.abs(f[a]) * sign0(v[a])
            return out

        if dim == 2:

            @wp.func
            def local_damping_torque(t: scalar, w: scalar, alpha: scalar):
                """As ``local_damping_force`` for the moment about z [N m] and the spin [rad/s]."""
                return -alpha * wp.abs(t) * sign0(w)

        else:

            @wp.func
            def local_damping_torque(t: vec, w: vec, alpha: scalar):
                """As ``local_damping_force`` per component of the moment [N m] and the spin [rad/s]."""
                out = vec()
                for a in range(3):
                    out[a] = -alpha * wp.abs(t[a]) * sign0(w[a])
                return out

    rolling_torque = None
    if rolling and dim == 2:

        @wp.func
        def rolling_torque(w_rel: scalar, nrm: vec, fn: scalar, mur: scalar, r_eff: scalar, i_r: scalar, dt: scalar):
            """Constant directional rolling-resistance torque (Zhou et al. 1999, Powder Technol. 102,
            54; Ai et al. 2011, Powder Technol. 206, 269, model A) on body i [N m]:
            M_r = -mu_r R* |F_n| w_rel/|w_rel|, w_rel = w_i - w_j [rad/s] (body j gets -M_r),
            R* = R_i R_j/(R_i + R_j) (R_i for a wall), mu_r the rolling friction coefficient. Its
            magnitude is capped at I_r |w_rel| / dt, I_r = 1/(1/I_i + 1/I_j) (I_i for a wall), the
            torque that stops the relative rolling within one step: without the cap the torque
            flips sign every step around w_rel = 0 (the model's known chatter). A particle at rest
            on a slope below the critical angle (tan theta_c = mu_r for a sphere or disc on a
            plane) then creeps at the O(dt) spin dt T/I_r (T the driving moment) instead of
            chattering (measured: exactly that creep, tests/verification/test_rolling_resistance.py)."""
            cap = wp.min(mur * r_eff * wp.abs(fn), i_r * wp.abs(w_rel) / dt)
            out = scalar(0.0)
            if w_rel > scalar(0.0):
                out = -cap
            elif w_rel < scalar(0.0):
                out = cap
            return out

    elif rolling:

        @wp.func
        def rolling_torque(w_rel: vec, nrm: vec, fn: scalar, mur: scalar, r_eff: scalar, i_r: scalar, dt: scalar):
            """As the 2D form with the rolling part of the relative spin, w_r = w_rel - (w_rel.n) n
            (spin about the normal is twisting, not rolling, and is not resisted):
            M_r = -min(mu_r R* |F_n|, I_r |w_r| / dt) w_r/|w_r| [N m]."""
            wr = w_rel - wp.dot(w_rel, nrm) * nrm
            lw = wp.length(wr)
            out = vec()
            if lw > scalar(0.0):
                out = -wp.min(mur * r_eff * wp.abs(fn), i_r * lw / dt) / lw * wr
            return out

    epsd_torque = None
    if epsd and dim == 2:

        @wp.func
        def epsd_torque(th: scalar, w_rel: scalar, nrm: vec, fn: scalar, mur: scalar, r_eff: scalar, kr: scalar,
                        cr: scalar, dt: scalar):
            """Elastic-plastic spring-dashpot rolling resistance (Iwashita & Oda 1998; Ai et al. 2011,
            model C) on body i [N m] (body j gets the opposite): a rolling spring of stiffness k_r
            [N m/rad] on the accumulated relative rolling angle theta (history, incremented by
            w_rel dt) and a dashpot c_r: M = -k_r theta - c_r w_rel, capped at the full mobilisation
            torque mu_r R* |F_n| (then theta is reset so that the capped torque is the spring's and
            the dashpot's, as the Coulomb cap of the tangential spring; Ai's variant with f = 1).
            Below the cap the contact holds a static moment: a sphere on a slope below the critical
            angle stays at rest. Returns (M [N m], new theta [rad])."""
            th_new = th + w_rel * dt
            m = -kr * th_new - cr * w_rel
            cap = mur * r_eff * wp.abs(fn)
            if wp.abs(m) > cap:
                m = wp.sign(m) * cap
                th_new = -(m + cr * w_rel) / kr
            return m, th_new

    elif epsd:

        @wp.func
        def epsd_torque(th: vec, w_rel: vec, nrm: vec, fn: scalar, mur: scalar, r_eff: scalar, kr: scalar,
                        cr: scalar, dt: scalar):
            """As the 2D form on the rolling part w_r = w_rel - (w_rel.n) n of the relative spin, with
            the rolling angle vector theta kept in the contact plane as the contact turns."""
            wr = w_rel - wp.dot(w_rel, nrm) * nrm
            th_new = rotate_history(th, nrm) + wr * dt
            m = -kr * th_new - cr * wr
            cap = mur * r_eff * wp.abs(fn)
            lm = wp.length(m)
            if lm > cap:
                if lm > scalar(0.0):
                    m = m * (cap / lm)
                th_new = -(m + cr * wr) / kr
            return m, th_new

    return SimpleNamespace(
        vec=vec,
        epsd_torque=epsd_torque,
        rolling_torque=rolling_torque,
        local_damping_force=local_damping_force,
        local_damping_torque=local_damping_torque,
        hertz_response=hertz_response,
        hertz_release_energy=hertz_release_energy,
        hertz_normal_energy=hertz_normal_energy,
        linear_normal_energy=linear_normal_energy,
        hertz_window=hertz_window,
        linear_response=linear_response,
        linear_window=linear_window,
        window_fraction=window_fraction,
        window_possible=window_possible,
        damping_coefficient=damping_coefficient,
        linear_normal=linear_normal,
        rotate_history=rotate_history,
        linear_tangential=linear_tangential,
        spin_velocity=spin_velocity,
        moment=moment,
    )
