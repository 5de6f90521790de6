"""Contact laws as small ``@wp.func`` building blocks.

Each law is built for one (dimension, scalar type, feature set) by :func:`make_laws`
(Warp needs concrete types; literals are written ``scalar(0.5)`` so the same source
compiles for float32 and float64). Kernels only gather inputs, call these laws and
scatter the results; a new law (Hertz-Mindlin, rolling resistance) is a new function
selected at codegen by ``wp.static``, not a rewrite of the kernels.

Sign conventions (all laws): ``n`` is the unit contact normal pointing from body j to
body i; ``delta > 0`` is the overlap [m]; ``vn = dot(v_rel, n)`` with
``v_rel = v_contact_i - v_contact_j`` (so ``vn < 0`` while approaching); forces are the
forces ON body i [N].
"""

import functools
from types import SimpleNamespace

import warp as wp


@functools.cache
def make_laws(
    dim: int, scalar: type, clip_normal: bool, friction: bool = False, tangential_damping: bool = False
) -> SimpleNamespace:
    """Build the contact-law functions for one dimension, scalar type and feature set.

    Returns a namespace with ``damping_coefficient``, ``linear_normal``,
    ``rotate_history``, ``linear_tangential``, the whole-contact law ``linear_response``
    (what the force kernel calls for pair and wall contacts alike) and the
    dimension-specific kinematics ``spin_velocity`` (omega x r) and ``moment`` (r x F).
    ``friction``/``tangential_damping`` compile the tangential terms in or out.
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
        lft = wp.length(ft)
        xi_new = xi
        if lft > cap:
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
    def linear_response(
        delta: scalar,
        nrm: vec,
        vrel: vec,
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
        friction); ``hist``: tangential spring before this step [m]; law parameters kn, kt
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
        fn = linear_normal(delta, vn, kn, cn)
        fnd = fn - kn * delta
        ed = wp.float64(-fnd * vn * scalar(0.5) * dt)
        ft = vec()
        h = hist
        ef = wp.float64(0.0)
        e_el = scalar(0.5) * kn * delta * delta
        if wp.static(friction):
            vt = vrel - vn * nrm
            h = rotate_history(hist, nrm) + vt * dt
            ct = scalar(0.0)
            if wp.static(tangential_damping):
                ct = damping_coefficient(zt, kt, m_eff)
            ft, h = linear_tangential(h, vt, kt, ct, mu, fn)
            ef = wp.float64(-wp.dot(ft, vt) * scalar(0.5) * dt - scalar(0.5) * kt * (wp.dot(h, h) - wp.dot(hist, hist)))
            e_el += scalar(0.5) * kt * wp.dot(h, h)
        return fn, ft, h, fnd, ed, ef, e_el

    return SimpleNamespace(
        vec=vec,
        linear_response=linear_response,
        damping_coefficient=damping_coefficient,
        linear_normal=linear_normal,
        rotate_history=rotate_history,
        linear_tangential=linear_tangential,
        spin_velocity=spin_velocity,
        moment=moment,
    )
