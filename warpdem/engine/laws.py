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
def make_laws(dim: int, scalar: type, clip_normal: bool) -> SimpleNamespace:
    """Build the contact-law functions for one dimension and scalar type.

    Returns a namespace with ``damping_coefficient``, ``linear_normal``,
    ``rotate_history``, ``linear_tangential`` and the dimension-specific kinematics
    ``spin_velocity`` (omega x r) and ``moment`` (r x F).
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

    return SimpleNamespace(
        vec=vec,
        damping_coefficient=damping_coefficient,
        linear_normal=linear_normal,
        rotate_history=rotate_history,
        linear_tangential=linear_tangential,
        spin_velocity=spin_velocity,
        moment=moment,
    )
