"""The simulation loop compiled with numba: the fast path of :func:`~loadid_cli.simulate.simulate`.

The same equations as the numpy reference (``engine._run`` with
:class:`~loadid_cli.simulate.dynamics.ConstrainedDynamics`,
:class:`~loadid_cli.simulate.control.AdaptiveController` and
:class:`~loadid_cli.estimators.recursive.OnlineRLS`), written as loops over 3-vectors so that
one control step is one compiled call instead of about 660 numpy calls. Two steps use other,
equivalent algorithms: the RLS update rotates the new rows into the square-root information
factor with Givens rotations, the offsets' columns first (the reference factors the stacked
array by LAPACK's QR in the parameters' order; both give the same ``RᵀR`` and θ, up to the
signs of the rows of ``R`` and the order of the columns), and the projection onto
SO(3) takes Newton–Schulz steps (the reference's SVD; both give the polar factor). The order
of the floating-point operations differs from the reference, so a run agrees with it to
rounding (``tests/simulate/test_fast.py`` checks the whole log to 1e-9; the difference is
about 1e-12), not bit for bit.

Every scratch array is made once per run (``_eval_space``, ``_rk4_space`` and in ``_loop``),
so a step allocates nothing. The helpers of the loop are inlined into it
(``inline="always"``), so a run loads two cached kernels: ``_loop`` and ``_rk4_rotations``
(the desired rotations of the set-up, :func:`rk4_rotations`). Loading a cached kernel is
cheap; the first one of a process also makes numba import and prepare its typing context,
which is most of what a fresh ``loadid simulate`` pays for numba (docs/simulate.md, Speed).

numba is an optional dependency (``pip install 'loadid[fast]'``); without it
:data:`AVAILABLE` is False and the simulator runs the numpy reference. Compiled kernels are
cached on disk (``cache=True``), so only the first run on a machine pays the compilation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:  # pragma: no cover - depends on the environment
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover
    numba = None
    AVAILABLE = False

__all__ = ["AVAILABLE", "run_loop", "rk4_rotations"]


def _jit(func):
    return numba.njit(cache=True, fastmath=False)(func) if AVAILABLE else func


def _jit_inline(func):
    return numba.njit(cache=True, fastmath=False, inline="always")(func) if AVAILABLE else func


@_jit
def _mv_into(m, x, out):
    """``out = m x``, each component summed from 0 in the order of the columns."""
    rows, cols = m.shape
    for i in range(rows):
        acc_i = 0.0
        for j in range(cols):
            acc_i += m[i, j] * x[j]
        out[i] = acc_i


@_jit
def _tv(m, x):
    """``mᵀ x`` for a 3×3 ``m``, as a tuple, summed from 0 as :func:`_mv_into` sums."""
    return (((0.0 + m[0, 0] * x[0]) + m[1, 0] * x[1]) + m[2, 0] * x[2],
            ((0.0 + m[0, 1] * x[0]) + m[1, 1] * x[1]) + m[2, 1] * x[2],
            ((0.0 + m[0, 2] * x[0]) + m[1, 2] * x[1]) + m[2, 2] * x[2])


@_jit
def _t3(m, x):
    """``mᵀ x`` for a 3×3 ``m`` and a 3-vector, as a tuple (no allocation)."""
    return (m[0, 0] * x[0] + m[1, 0] * x[1] + m[2, 0] * x[2],
            m[0, 1] * x[0] + m[1, 1] * x[1] + m[2, 1] * x[2],
            m[0, 2] * x[0] + m[1, 2] * x[1] + m[2, 2] * x[2])


@_jit
def _m3(m, x0, x1, x2):
    """``m x`` for a 3×3 ``m`` and the vector ``(x0, x1, x2)``, as a tuple."""
    return (m[0, 0] * x0 + m[0, 1] * x1 + m[0, 2] * x2,
            m[1, 0] * x0 + m[1, 1] * x1 + m[1, 2] * x2,
            m[2, 0] * x0 + m[2, 1] * x1 + m[2, 2] * x2)


@_jit
def _c3(a0, a1, a2, b0, b1, b2):
    """``a × b`` as a tuple."""
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


@_jit
def _schulz_step(rl, r0):
    """One Newton–Schulz step ``R (3I − RᵀR)/2`` into ``r0`` (the reference's, on the load's
    rotation)."""
    for a in range(3):
        for b in range(3):
            acc_ab = 0.0
            for c in range(3):
                rtr = rl[0, c] * rl[0, b] + rl[1, c] * rl[1, b] + rl[2, c] * rl[2, b]
                acc_ab += rl[a, c] * ((3.0 if c == b else 0.0) - rtr)
            r0[a, b] = 0.5 * acc_ab


@_jit
def _grasp_angle_error(r0, ri, gt, m):
    """The axial vector of ``R₀ᵀ R_i R_0iᵀ`` (``gt = R_0iᵀ``), as a tuple; ``m`` a 3×3
    scratch array."""
    for a in range(3):
        for b in range(3):
            acc_ab = 0.0
            for c in range(3):
                x = r0[0, a] * ri[0, c] + r0[1, a] * ri[1, c] + r0[2, a] * ri[2, c]
                acc_ab += x * gt[c, b]
            m[a, b] = acc_ab
    return (0.5 * (m[2, 1] - m[1, 2]), 0.5 * (m[0, 2] - m[2, 0]), 0.5 * (m[1, 0] - m[0, 1]))


@_jit
def _affine6(m, x, b, sign, out):
    """``out = m x + sign · b`` for a 6×6 ``m``."""
    for a in range(6):
        acc_a = sign * b[a]
        for q in range(6):
            acc_a += m[a, q] * x[q]
        out[a] = acc_a


@_jit_inline
def _evaluate(  # noqa: PLR0913 - a compiled kernel takes arrays, not objects
    p, rot, v, w, u, ext, has_ext, dyn, mats, out_acc, out_dom, out_lw, out_drift, ws,
):
    """``ConstrainedDynamics.evaluate``; ``dyn = (mass, alpha)``, ``mats`` its constants.

    Fills the world-axes accelerations (N+1, 3), the wrenches on the load (N, 6) and the
    drift (N, 2): largest position and angle components. ``ws`` is the scratch space of
    :func:`_eval_space` (no array is allocated per call).
    """
    inertia, gpos, grot_t, mi, ji, tmat, tt, ttm, cinv, gravity = mats
    r0, rhs, hs, beta, drift, v6, m33, a0, ai, lam = ws
    mass, alpha = dyn[0], dyn[1]
    n = gpos.shape[0]
    _schulz_step(rot[0], r0)
    w0 = _t3(r0, w[0])
    g = _t3(r0, gravity)
    iw = _m3(inertia, w0[0], w0[1], w0[2])
    gy = _c3(w0[0], w0[1], w0[2], iw[0], iw[1], iw[2])
    rhs[0], rhs[1], rhs[2] = mass * g[0], mass * g[1], mass * g[2]
    rhs[3], rhs[4], rhs[5] = -gy[0], -gy[1], -gy[2]
    if has_ext:
        fe = _t3(r0, ext[:3])
        te = _t3(r0, ext[3:])
        rf = _c3(gpos[0, 0], gpos[0, 1], gpos[0, 2], fe[0], fe[1], fe[2])
        for a in range(3):
            rhs[a] += fe[a]
            rhs[3 + a] += te[a] + rf[a]
    a2 = alpha * alpha
    for i in range(n):
        we = _t3(r0, w[i + 1])
        dp = _t3(r0, p[i + 1] - p[0])
        dv = _t3(r0, v[i + 1] - v[0])
        fu = _t3(r0, u[i, :3])
        tu = _t3(r0, u[i, 3:])
        jw = _m3(ji[i], we[0], we[1], we[2])
        gyr = _c3(we[0], we[1], we[2], jw[0], jw[1], jw[2])
        r = gpos[i]
        w0r = _c3(w0[0], w0[1], w0[2], r[0], r[1], r[2])
        cen = _c3(w0[0], w0[1], w0[2], w0r[0], w0r[1], w0r[2])
        cr = _grasp_angle_error(r0, rot[i + 1], grot_t[i], m33)
        for a in range(3):
            cp = dp[a] - r[a]
            hs[i, a] = fu[a]
            hs[i, 3 + a] = tu[a] - gyr[a]
            beta[i, a] = cen[a] - 2.0 * alpha * (dv[a] - w0r[a]) - a2 * cp
            beta[i, 3 + a] = -2.0 * alpha * (we[a] - w0[a]) - a2 * cr[a]
            drift[i, a] = cp
            drift[i, 3 + a] = cr[a]
        _mv_into(ttm[i], beta[i], v6)
        _affine6(tt[i], hs[i], v6, -1.0, ai)
        for a in range(6):
            rhs[a] += ai[a]
    _mv_into(cinv, rhs, a0)
    x = _m3(r0, a0[0], a0[1], a0[2])
    y = _m3(r0, a0[3], a0[4], a0[5])
    for a in range(3):
        out_acc[0, a], out_dom[0, a] = x[a], y[a]
    for i in range(n):
        _affine6(tmat[i], a0, beta[i], 1.0, ai)  # ẍ_i = T_i ẍ₀ + β_i
        _affine6(mi[i], ai, hs[i], -1.0, lam)  # λ_i = M_i ẍ_i − h_i^Σ
        x = _m3(r0, ai[0], ai[1], ai[2])
        y = _m3(r0, ai[3], ai[4], ai[5])
        f = _m3(r0, lam[0], lam[1], lam[2])
        t = _m3(r0, lam[3], lam[4], lam[5])
        dpw = _m3(r0, drift[i, 0], drift[i, 1], drift[i, 2])
        drw = _m3(r0, drift[i, 3], drift[i, 4], drift[i, 5])
        for a in range(3):
            out_acc[i + 1, a], out_dom[i + 1, a] = x[a], y[a]
            out_lw[i, a], out_lw[i, 3 + a] = -f[a], -t[a]
        out_drift[i, 0] = max(abs(dpw[0]), abs(dpw[1]), abs(dpw[2]))
        out_drift[i, 1] = max(abs(drw[0]), abs(drw[1]), abs(drw[2]))


@_jit_inline
def _distributed(k, dm, lever, pinv, gravity, theta, rot1, ws):  # noqa: PLR0913 - kernel
    """``AdaptiveController.distributed_wrench`` at step ``k``: ``G⁺ φ θ̂`` into ``hd`` (6N,)."""
    d_rot, _, _, d_acc, d_w, d_dw = dm
    hd, a1, inertia, h0 = ws
    rd, wd, dwd = d_rot[k], d_w[k], d_dw[k]
    r = _m3(rd, lever[0, 0], lever[0, 1], lever[0, 2])
    wr = _c3(wd[0], wd[1], wd[2], r[0], r[1], r[2])
    c1 = _c3(dwd[0], dwd[1], dwd[2], r[0], r[1], r[2])
    c2 = _c3(wd[0], wd[1], wd[2], wr[0], wr[1], wr[2])
    for a in range(3):
        a1[a] = d_acc[k, a] + c1[a] + c2[a] - gravity[a]
    acc = _t3(rot1, a1)
    w1 = _t3(rot1, wd)
    dw1 = _t3(rot1, dwd)
    m, mx, my, mz = theta[0], theta[1], theta[2], theta[3]
    inertia[0, 0], inertia[0, 1], inertia[0, 2] = theta[4], theta[5], theta[6]
    inertia[1, 0], inertia[1, 1], inertia[1, 2] = theta[5], theta[7], theta[8]
    inertia[2, 0], inertia[2, 1], inertia[2, 2] = theta[6], theta[8], theta[9]
    t1 = _c3(dw1[0], dw1[1], dw1[2], mx, my, mz)
    wm = _c3(w1[0], w1[1], w1[2], mx, my, mz)
    t2 = _c3(w1[0], w1[1], w1[2], wm[0], wm[1], wm[2])
    idw = _m3(inertia, dw1[0], dw1[1], dw1[2])
    iw = _m3(inertia, w1[0], w1[1], w1[2])
    t3 = _c3(w1[0], w1[1], w1[2], iw[0], iw[1], iw[2])
    t4 = _c3(mx, my, mz, acc[0], acc[1], acc[2])
    for a in range(3):
        h0[a] = m * acc[a] + t1[a] + t2[a]
        h0[3 + a] = idw[a] + t3[a] + t4[a]
    _mv_into(pinv, h0, hd)


@_jit_inline
def _command(k, dm, ctl, theta, rots, pos, vel, omg, ws):  # noqa: PLR0913 - kernel
    """``AdaptiveController.command``: the control wrenches into ``u`` (N, 6), world axes."""
    d_rot, d_pos, d_vel, d_acc, d_w, d_dw = dm
    lever, grasp_rot, pinv, gains, gravity = ctl
    u, err, rdi, me, lin, ang, dist = ws  # err: a^d, v^d − v, p^d − p, ω̇^d, ω^d − ω, e
    hd = dist[0]
    n = lever.shape[0]
    rd, wd, dwd = d_rot[k], d_w[k], d_dw[k]
    _distributed(k, dm, lever, pinv, gravity, theta, rots[0], dist)
    for i in range(n):
        ri = rots[i]
        r = _m3(rd, lever[i, 0], lever[i, 1], lever[i, 2])
        wr = _c3(wd[0], wd[1], wd[2], r[0], r[1], r[2])
        c1 = _c3(dwd[0], dwd[1], dwd[2], r[0], r[1], r[2])
        c2 = _c3(wd[0], wd[1], wd[2], wr[0], wr[1], wr[2])
        # orientation error: axial vector of R_i^d R_iᵀ with R_i^d = R^d R_1i
        gr = grasp_rot[i]
        for a in range(3):
            for b in range(3):
                rdi[a, b] = rd[a, 0] * gr[0, b] + rd[a, 1] * gr[1, b] + rd[a, 2] * gr[2, b]
        for a in range(3):
            for b in range(3):
                me[a, b] = rdi[a, 0] * ri[b, 0] + rdi[a, 1] * ri[b, 1] + rdi[a, 2] * ri[b, 2]
        e = (0.5 * (me[2, 1] - me[1, 2]), 0.5 * (me[0, 2] - me[2, 0]),
             0.5 * (me[1, 0] - me[0, 1]))
        for a in range(3):
            err[0, a] = d_acc[k, a] + c1[a] + c2[a]
            err[1, a] = d_vel[k, a] + wr[a] - vel[i, a]
            err[2, a] = d_pos[k, a] + r[a] - pos[i, a]
            err[3, a] = dwd[a]
            err[4, a] = wd[a] - omg[i, a]
            err[5, a] = e[a]
        m_i, d_i, k_i = gains[0, i], gains[1, i], gains[2, i]
        la, lv, lp = _t3(ri, err[0]), _t3(ri, err[1]), _t3(ri, err[2])
        ldw, lw, le = _t3(ri, err[3]), _t3(ri, err[4]), _t3(ri, err[5])
        for a in range(3):
            lin[a] = la[a] * m_i[a] + lv[a] * d_i[a] + lp[a] * k_i[a] + hd[6 * i + a]
            ang[a] = (ldw[a] * m_i[3 + a] + lw[a] * d_i[3 + a] + le[a] * k_i[3 + a]
                      + hd[6 * i + 3 + a])
        f = _m3(ri, lin[0], lin[1], lin[2])
        t = _m3(ri, ang[0], ang[1], ang[2])
        wl = _t3(ri, omg[i])
        jw = _m3(ri, m_i[3] * wl[0], m_i[4] * wl[1], m_i[5] * wl[2])
        g = _c3(omg[i, 0], omg[i, 1], omg[i, 2], jw[0], jw[1], jw[2])
        for a in range(3):
            u[i, a] = f[a]
            u[i, 3 + a] = t[a] + g[a]


@_jit
def _regressor(a, w, dw, g, phi):
    """``models.regressor`` for one sample into ``phi`` (6, 10); the vectors as tuples."""
    phi[:] = 0.0
    ax, ay, az = a[0] - g[0], a[1] - g[1], a[2] - g[2]
    wx, wy, wz = w[0], w[1], w[2]
    bx, by, bz = dw[0], dw[1], dw[2]
    phi[0, 0], phi[1, 0], phi[2, 0] = ax, ay, az
    wxx, wyy, wzz = wx * wx, wy * wy, wz * wz
    phi[0, 1], phi[0, 2], phi[0, 3] = -(wyy + wzz), wx * wy - bz, wx * wz + by
    phi[1, 1], phi[1, 2], phi[1, 3] = wx * wy + bz, -(wxx + wzz), wy * wz - bx
    phi[2, 1], phi[2, 2], phi[2, 3] = wx * wz - by, wy * wz + bx, -(wxx + wyy)
    phi[3, 2], phi[3, 3] = az, -ay
    phi[4, 1], phi[4, 3] = -az, ax
    phi[5, 1], phi[5, 2] = ay, -ax
    phi[3, 4], phi[3, 5], phi[3, 6] = bx, by - wx * wz, bz + wx * wy
    phi[3, 7], phi[3, 8], phi[3, 9] = -wy * wz, wyy - wzz, wy * wz
    phi[4, 4], phi[4, 5], phi[4, 6] = wx * wz, bx + wy * wz, wzz - wxx
    phi[4, 7], phi[4, 8], phi[4, 9] = by, bz - wx * wy, -wx * wz
    phi[5, 4], phi[5, 5], phi[5, 6] = -wx * wy, wxx - wyy, bx - wy * wz
    phi[5, 7], phi[5, 8], phi[5, 9] = wx * wy, by + wx * wz, bz


@_jit
def _givens_row(rls_r, rls_z, row, y):
    """Rotate one weighted row ``(row, y)`` into the triangular ``[R z]`` (in place)."""
    n = rls_r.shape[0]
    for j in range(n):
        b = row[j]
        if b == 0.0:
            continue
        a = rls_r[j, j]
        r = np.sqrt(a * a + b * b)  # not hypot (3x slower): |a| >= the prior, b != 0
        c, s = a / r, b / r
        rls_r[j, j] = r
        row[j] = 0.0
        for q in range(j + 1, n):
            rq, xq = rls_r[j, q], row[q]
            rls_r[j, q] = c * rq + s * xq
            row[q] = c * xq - s * rq
        zj = rls_z[j]
        rls_z[j] = c * zj + s * y
        y = c * y - s * zj


@_jit
def _rls_update(rls_r, rls_z, r0, z0, rows, rhs, lam, scratch, theta):  # noqa: PLR0913
    """``OnlineRLS._update_rows``: the square-root information update, then θ = R⁻¹ z.

    The QR of the stacked array of ``OnlineRLS``'s notes, done row by row with Givens
    rotations on the triangular factor (the same ``R`` up to the signs of its rows, which
    leave ``RᵀR`` and θ unchanged), without allocating: ``rows`` are rotated in place,
    ``scratch`` (p,) holds a prior row, θ goes into ``theta``.
    """
    n = rls_r.shape[0]
    if lam < 1.0:
        sl = np.sqrt(lam)
        for i in range(n):
            rls_z[i] *= sl
            for q in range(n):
                rls_r[i, q] *= sl
        f = np.sqrt(1.0 - lam)
        for i in range(n):
            for q in range(n):
                scratch[q] = f * r0[i, q]
            _givens_row(rls_r, rls_z, scratch, f * z0[i])
    for k in range(rows.shape[0]):
        _givens_row(rls_r, rls_z, rows[k], rhs[k])
    for i in range(n - 1, -1, -1):
        acc = rls_z[i]
        for q in range(i + 1, n):
            acc -= rls_r[i, q] * theta[q]
        theta[i] = acc / rls_r[i, i]


@_jit_inline
def _observe(j0, j1, log, est, rls, theta_ctl, ws):  # noqa: PLR0913 - compiled kernel
    """``AdaptiveController.observe`` of the samples ``j0 … j1 − 1``; updates ``theta_ctl``.

    ``ws = (rows, rhs, phi, y, scratch)``: room for ``estimator_every`` samples' rows.
    """
    measured, rots, acc, omg, dom = log
    transforms, pinv, gravity, net, lam = est
    rls_r, rls_z, r0, z0, rls_theta = rls
    n = measured.shape[1]
    n_rows = 6 if net else 6 * n
    m0 = n_rows  # the columns are in the order of run_loop: the offsets, then the 10 inertial
    t = j1 - j0
    rows = ws[0][:t * n_rows]
    rhs = ws[1][:t * n_rows]
    phi0, y, scratch = ws[2], ws[3], ws[4]
    rows[:] = 0.0
    for s in range(t):
        j = j0 + s
        r1 = rots[j, 1]
        _regressor(_tv(r1, acc[j, 1]), _tv(r1, omg[j, 1]), _tv(r1, dom[j, 1]),
                   _tv(r1, gravity), phi0)
        weight = np.sqrt(lam ** (t - 1 - s)) if t > 1 else 1.0
        base = s * n_rows
        if net:
            y[:6] = 0.0
            for i in range(n):
                mi = measured[j, i]
                ti = transforms[i]
                for a in range(6):
                    acc_a = 0.0
                    for q in range(6):
                        acc_a += ti[a, q] * mi[q]
                    y[a] += acc_a
            rows[base:base + 6, m0:m0 + 10] = phi0
        else:
            for i in range(n):
                for a in range(6):
                    y[6 * i + a] = measured[j, i, a]
            for a in range(n_rows):  # G⁺ φ
                for b in range(10):
                    acc_ab = 0.0
                    for q in range(6):
                        acc_ab += pinv[a, q] * phi0[q, b]
                    rows[base + a, m0 + b] = acc_ab
        for q in range(n_rows):
            rows[base + q, q] = 1.0
        rows[base:base + n_rows] *= weight
        for q in range(n_rows):
            rhs[base + q] = y[q] * weight
    _rls_update(rls_r, rls_z, r0, z0, rows, rhs, lam ** t if t > 1 else lam, scratch,
                rls_theta)
    ok = rls_theta[m0] > 0
    for q in range(m0, m0 + 10):
        ok = ok and np.isfinite(rls_theta[q])
    if ok:
        theta_ctl[:] = rls_theta[m0:m0 + 10]


#: Newton–Schulz steps X ← X (3I − XᵀX)/2 converge quadratically to the polar factor (the
#: nearest rotation, as the reference's SVD gives it); a matrix off SO(3) by O(Δt⁵) needs one
#: or two. Beyond this many, or from far off, the SVD is used.
_POLAR_STEPS = 6
_POLAR_TOL = 1e-15


@_jit
def _orthonormalize(m, out, x, y):
    """The nearest rotation to ``m`` into ``out`` (Newton–Schulz, SVD as the fallback);
    ``x`` and ``y`` are 3×3 scratch arrays."""
    x[:] = m
    for _ in range(_POLAR_STEPS):
        off = 0.0
        for a in range(3):
            for b in range(3):
                xtx = x[0, a] * x[0, b] + x[1, a] * x[1, b] + x[2, a] * x[2, b]
                y[a, b] = (3.0 if a == b else 0.0) - xtx
                off = max(off, abs(xtx - (1.0 if a == b else 0.0)))
        if off < _POLAR_TOL:
            out[:] = x
            return
        if off > 0.5:
            break
        for a in range(3):
            r0, r1, r2 = x[a, 0], x[a, 1], x[a, 2]
            for b in range(3):
                out[a, b] = 0.5 * (r0 * y[0, b] + r1 * y[1, b] + r2 * y[2, b])
        x[:] = out
    u, _, vt = np.linalg.svd(m)
    for a in range(3):
        for b in range(3):
            acc_ab = 0.0
            for q in range(3):
                acc_ab += u[a, q] * vt[q, b]
            out[a, b] = acc_ab


@_jit
def _rot_rate(w, rot, out):
    """``Ṙ = S(ω) R`` of every body into ``out``."""
    for b in range(rot.shape[0]):
        for c in range(3):
            col = _c3(w[b, 0], w[b, 1], w[b, 2], rot[b, 0, c], rot[b, 1, c], rot[b, 2, c])
            out[b, 0, c], out[b, 1, c], out[b, 2, c] = col


@_jit_inline
def _rk4(state, u, ext, has_ext, dyn, mats, first, dt, new, ws):  # noqa: PLR0913 - kernel
    """``ConstrainedDynamics.rk4_step``; ``first`` = the accelerations at ``state``.

    ``state = (p, R, v, w)``; the state at the end of the step goes into ``new`` (arrays of
    the same shapes); ``ws`` is the scratch space of :func:`_rk4_space`.
    """
    p, rot, v, w = state
    p_new, r_new, v_new, w_new = new
    kp, kr, kv, kw, sp, sr, sv, sw, lw, drift, x33, y33, ev = ws  # k[s]: (ṗ, Ṙ, v̇, ω̇) of stage s
    nb = p.shape[0]
    kp[0] = v
    _rot_rate(w, rot, kr[0])
    kv[0], kw[0] = first
    for stage in range(1, 4):
        h = dt if stage == 3 else 0.5 * dt
        for b in range(nb):
            for a in range(3):
                sp[b, a] = p[b, a] + h * kp[stage - 1, b, a]
                sv[b, a] = v[b, a] + h * kv[stage - 1, b, a]
                sw[b, a] = w[b, a] + h * kw[stage - 1, b, a]
                for c in range(3):
                    sr[b, a, c] = rot[b, a, c] + h * kr[stage - 1, b, a, c]
        _evaluate(sp, sr, sv, sw, u, ext, has_ext, dyn, mats, kv[stage], kw[stage], lw, drift,
                  ev)
        kp[stage] = sv
        _rot_rate(sw, sr, kr[stage])
    h = dt / 6.0
    for b in range(nb):
        for a in range(3):
            p_new[b, a] = p[b, a] + h * (kp[0, b, a] + 2.0 * (kp[1, b, a] + kp[2, b, a])
                                         + kp[3, b, a])
            v_new[b, a] = v[b, a] + h * (kv[0, b, a] + 2.0 * (kv[1, b, a] + kv[2, b, a])
                                         + kv[3, b, a])
            w_new[b, a] = w[b, a] + h * (kw[0, b, a] + 2.0 * (kw[1, b, a] + kw[2, b, a])
                                         + kw[3, b, a])
            for c in range(3):
                sr[b, a, c] = rot[b, a, c] + h * (kr[0, b, a, c] + 2.0 * (
                    kr[1, b, a, c] + kr[2, b, a, c]) + kr[3, b, a, c])
        _orthonormalize(sr[b], r_new[b], x33, y33)


@_jit
def _eval_space(n):
    """Scratch arrays of :func:`_evaluate` for ``n`` arms."""
    return (np.empty((3, 3)), np.empty(6), np.empty((n, 6)), np.empty((n, 6)),
            np.empty((n, 6)), np.empty(6), np.empty((3, 3)), np.empty(6), np.empty(6),
            np.empty(6))


@_jit
def _rk4_space(nb):
    """Scratch arrays of :func:`_rk4` for ``nb`` bodies (the load and the arms)."""
    return (np.empty((4, nb, 3)), np.empty((4, nb, 3, 3)), np.empty((4, nb, 3)),
            np.empty((4, nb, 3)), np.empty((nb, 3)), np.empty((nb, 3, 3)), np.empty((nb, 3)),
            np.empty((nb, 3)), np.empty((nb - 1, 6)), np.empty((nb - 1, 2)), np.empty((3, 3)),
            np.empty((3, 3)), _eval_space(nb - 1))


@_jit
def _loop(  # noqa: PLR0913 - a compiled kernel takes arrays and tuples of them, not objects
    state, dm, ctl, dyn, mats, est, rls, theta_ctl, errors, contact, has_ext, every, dt, out,
):
    """The control loop of ``engine._run``; fills ``out``.

    Every scratch array is made once here, so that a step allocates nothing.
    """
    p0, rot0, v0, w0 = state
    offsets, noise = errors
    pos_l, rots_l, vel_l, omg_l, acc_l, dom_l, true_w, measured, theta_used, dr_p, dr_r = out
    steps = pos_l.shape[0] - 1
    nb = p0.shape[0]
    n = nb - 1
    p, rot, v, w = p0.copy(), rot0.copy(), v0.copy(), w0.copy()
    nxt = (np.empty_like(p), np.empty_like(rot), np.empty_like(v), np.empty_like(w))
    acc = np.empty((nb, 3))
    dom = np.empty((nb, 3))
    lw = np.empty((n, 6))
    drift = np.empty((n, 2))
    ev_ws = _eval_space(n)
    rk_ws = _rk4_space(nb)
    u = np.empty((n, 6))
    cmd_ws = (u, np.empty((6, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3),
              np.empty(3), (np.empty(6 * n), np.empty(3), np.empty((3, 3)), np.empty(6)))
    use_rls = rls[0].shape[0] > 0
    n_rows = 6 if est[3] else 6 * n
    n_par = max(rls[0].shape[0], 1)
    obs_ws = (np.empty((every * n_rows, n_par)), np.empty(every * n_rows), np.empty((6, 10)),
              np.empty(6 * n), np.empty(n_par))
    for k in range(steps + 1):
        _command(k, dm, ctl, theta_ctl, rot[1:], p[1:], v[1:], w[1:], cmd_ws)
        theta_used[k] = theta_ctl
        ext = contact[k]
        _evaluate(p, rot, v, w, u, ext, has_ext, dyn, mats, acc, dom, lw, drift, ev_ws)
        for i in range(n):
            ri = rot[i + 1]
            for a in range(3):  # the wrench on the load in the sensor frame: R_iᵀ f, R_iᵀ τ
                f_a = 0.0
                t_a = 0.0
                for q in range(3):
                    f_a += ri[q, a] * lw[i, q]
                    t_a += ri[q, a] * lw[i, 3 + q]
                true_w[k, i, a] = f_a
                true_w[k, i, 3 + a] = t_a
            for a in range(6):
                measured[k, i, a] = true_w[k, i, a] + offsets[i, a] + noise[k, i, a]
        pos_l[k], rots_l[k], vel_l[k], omg_l[k] = p, rot, v, w
        acc_l[k], dom_l[k] = acc, dom
        dr_p[k] = drift[:, 0].max()
        dr_r[k] = drift[:, 1].max()
        if use_rls and (k % every == every - 1 or k == steps):
            _observe(k - k % every, k + 1, (measured, rots_l, acc_l, omg_l, dom_l), est, rls,
                     theta_ctl, obs_ws)
        if k < steps:
            _rk4((p, rot, v, w), u, ext, has_ext, dyn, mats, (acc, dom), dt, nxt, rk_ws)
            p[:], rot[:], v[:], w[:] = nxt


@_jit
def _rk4_rotations(w, wm, dt, out):
    """``out[k+1] = Φ_k out[k]`` from ``out[0]`` (``Φ_k`` of ``desired_motion``), then every
    ``out[k]`` projected onto SO(3)."""
    s0, sm, s1 = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    k2, k3, k4 = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    phi, tmp, nxt = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    rk = out[0].copy()
    for k in range(wm.shape[0]):
        _skew_into(w[k], s0)
        _skew_into(wm[k], sm)
        _skew_into(w[k + 1], s1)
        _rate_step(sm, s0, 0.5 * dt, tmp, k2)  # K2 = S(ω_m)(I + h/2 K1), K1 = S(ω_k)
        _rate_step(sm, k2, 0.5 * dt, tmp, k3)  # K3 = S(ω_m)(I + h/2 K2)
        _rate_step(s1, k3, dt, tmp, k4)  # K4 = S(ω_k+1)(I + h K3)
        for a in range(3):
            for b in range(3):
                phi[a, b] = (1.0 if a == b else 0.0) + dt / 6.0 * (
                    s0[a, b] + 2.0 * k2[a, b] + 2.0 * k3[a, b] + k4[a, b])
        for a in range(3):
            for b in range(3):
                nxt[a, b] = phi[a, 0] * rk[0, b] + phi[a, 1] * rk[1, b] + phi[a, 2] * rk[2, b]
        rk[:] = nxt
        out[k + 1] = nxt
    m, x, y = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for k in range(out.shape[0]):
        m[:] = out[k]
        _orthonormalize(m, out[k], x, y)


@_jit
def _skew_into(v, s):
    s[0, 0], s[0, 1], s[0, 2] = 0.0, -v[2], v[1]
    s[1, 0], s[1, 1], s[1, 2] = v[2], 0.0, -v[0]
    s[2, 0], s[2, 1], s[2, 2] = -v[1], v[0], 0.0


@_jit
def _rate_step(s, k, h, tmp, out):
    """``out = s (I + h k)`` for 3×3 matrices; ``tmp`` scratch."""
    for a in range(3):
        for b in range(3):
            tmp[a, b] = (1.0 if a == b else 0.0) + h * k[a, b]
    for a in range(3):
        for b in range(3):
            out[a, b] = s[a, 0] * tmp[0, b] + s[a, 1] * tmp[1, b] + s[a, 2] * tmp[2, b]


def rk4_rotations(w: np.ndarray, wm: np.ndarray, dt: float,
                  rotation0: np.ndarray) -> np.ndarray:
    """RK4 of ``Ṙ = S(ω) R`` from ``rotation0``, each rotation projected onto SO(3).

    The compiled form of the rotation part of
    :func:`~loadid_cli.simulate.control.desired_motion` (which projects with the SVD; here
    Newton–Schulz steps, the same polar factor to rounding).

    Parameters
    ----------
    w : ndarray, shape (K + 1, 3)
        Angular velocity at the steps (world axes, rad/s).
    wm : ndarray, shape (K, 3)
        Angular velocity at the middle of each step.
    dt : float
        Step (s).
    rotation0 : ndarray, shape (3, 3)

    Returns
    -------
    ndarray, shape (K + 1, 3, 3)
    """
    out = np.empty((w.shape[0], 3, 3))
    out[0] = rotation0
    f64 = np.ascontiguousarray
    _rk4_rotations(f64(w, dtype=float), f64(wm, dtype=float), float(dt), out)
    return out


def run_loop(scenario: Any, dyn: Any, controller: Any, dmot: Any, log: Any,
             offsets: np.ndarray, noise: np.ndarray, state: Any) -> np.ndarray | None:
    """Run the compiled loop on the reference path's objects; fill ``log``.

    Returns the final RLS estimate (all its parameters), or None with the estimator off.
    """
    f64 = np.ascontiguousarray

    def arr(x):
        return f64(np.asarray(x, dtype=float))

    g = controller.gains
    body = dyn.body
    mats = (arr(dyn._inertia), arr(dyn._grasp_pos), arr(dyn._grasp_rot_t), arr(dyn._mi),
            arr(dyn._ji), arr(dyn._tmat), arr(dyn._tt), arr(dyn._ttm), arr(dyn._composite_inv),
            arr(dyn._gravity))
    dm = (arr(dmot.rotation), arr(dmot.position), arr(dmot.velocity), arr(dmot.acceleration),
          arr(dmot.angular_velocity), arr(dmot.angular_acceleration))
    ctl = (arr(controller.lever), arr(controller.grasp_rotations), arr(controller.grasp_pinv),
           arr(np.stack([g.inertia, g.damping, g.stiffness])), arr(controller.gravity))
    rls = controller.rls
    if rls is not None:
        # the offsets' columns first: each sample's rows then reach the inertial columns
        # without filling the offsets' rows of R, which halves the rotations of an update
        from ..estimators.recursive import reordered_sqrt_information as reordered

        perm = np.r_[10:rls.n_parameters, 0:10]
        n = rls.n_parameters
        rz, rz0 = reordered(rls._r, rls._z, perm), reordered(rls._r0, rls._z0, perm)
        state_rls = (f64(rz[:, :n]), f64(rz[:, n]), f64(rz0[:, :n]), f64(rz0[:, n]),
                     arr(rls._theta)[perm])
        lam = float(rls.forgetting)
    else:
        p0 = np.zeros((0, 0))
        state_rls = (p0, np.zeros(0), p0, np.zeros(0), np.zeros(0))
        lam = 1.0
    est = (arr(controller.transforms), arr(controller.grasp_pinv), arr(controller.gravity),
           controller.model == "net", lam)
    theta_ctl = arr(controller.theta).copy()
    contact = arr(log.contact)
    out = (log.pos, log.rots, log.vel, log.omg, log.acc, log.dom, log.true_w, log.measured,
           log.theta_used, log.drift_p, log.drift_r)
    _loop((arr(state.p), arr(state.R), arr(state.v), arr(state.w)), dm, ctl,
          np.array([float(body.mass), float(body.baumgarte)]), mats, est, state_rls,
          theta_ctl, (arr(offsets), arr(noise)), contact, bool(scenario.contacts),
          int(scenario.control.estimator_every), 1.0 / scenario.control.rate, out)
    controller.theta = theta_ctl
    if rls is None:
        return None
    theta = np.empty(rls.n_parameters)
    theta[perm] = state_rls[4]
    return theta

