"""Compiled kernels of the recursive least squares (the fast path of :mod:`.recursive`).

Two kernels, each the same algebra as a numpy reference in :mod:`.recursive` that the tests
compare it with (``tests/estimators/test_recursive_fast.py``, to 1e-10 relative):

* :func:`sri_update` — one step of :class:`~loadid_cli.estimators.recursive.OnlineRLS`: the
  QR factorisation of its stacked array (the reference calls LAPACK's ``dgeqrf``), here by
  Householder reflections that use the triangular structure of the stacked array, on
  preallocated arrays (no allocation per call).
* :func:`block_sums`, :func:`accumulate_blocks` and :func:`recurse_blocks` — a run of whole
  blocks of ``_BlockReplay`` with ``reset='none'``: the weighted Gram matrix of every block (the
  rows' zero entries skipped; a batch of blocks at a time, without the GIL), the
  block-to-block recursion (additions only, in order), and θ with ``diag P`` at the trajectory
  rows (a batch at a time on the worker threads, from the state before it) by eliminating the
  offsets' diagonal block first (:func:`_lanes_schur`, 32 systems at once) or a
  Jacobi-scaled Cholesky factorisation, without temporaries (the
  reference: a batched ``matmul``, a cumulative sum and batched Cholesky factorisations).

The order of the floating-point operations differs from the references, so the results agree
to rounding, not bit for bit. Loops are written so that the innermost one runs over contiguous
memory, with an unsigned index where it does not start at zero: numba wraps a negative signed
index around, a test at every access that keeps the compiler from vectorising the loop. Of
``fastmath`` only ``contract`` is on: a multiply and an add may fuse into one FMA (one rounding
instead of two), but no sum is reordered, so a single sum is not vectorised: the Gram tiles
keep independent sums in registers instead, and the solves run side by side in lanes (the
innermost loop over independent systems, which the compiler vectorises). The one exception is
the Gram matrix of the columns that all rows share (:func:`_shared_dots`), whose dot products
over a block's rows may be split into vector lanes (``reassoc``).

This module imports numba; :mod:`.recursive` imports it only when a kernel is first needed,
and runs the numpy reference when numba is not installed. Compiled kernels are cached on disk
(``cache=True``): only the first run on a machine pays the compilation.
"""

from __future__ import annotations

import numba
import numpy as np

# the trajectory's CSV text (Trajectory.csv_parts) is written by this, re-exported here
from .._numtext import rows_pieces

__all__ = ["sri_update", "block_sums", "block_stats", "recurse_blocks", "accumulate_blocks",
           "supports", "rows_pieces", "warm_up"]


def _jit(func):
    return numba.njit(cache=True, fastmath={"contract"})(func)


def _jit_nogil(func):
    # an entry point that runs long on arrays alone: without the GIL, so that a worker thread
    # builds the next chunk's rows meanwhile (RecursiveLeastSquares.replay). The per-update
    # kernels keep the GIL: releasing it costs more than their microseconds gain.
    return numba.njit(cache=True, fastmath={"contract"}, nogil=True)(func)


@_jit
def _accumulate(mat, nrows, j, m, s):
    """``s[j+1:m] += Σ_i mat[i, j] · mat[i, j+1:m]`` over the rows with a nonzero in column j."""
    q0, qm = np.uint64(j + 1), np.uint64(m)  # unsigned: see _lanes_schur
    for i in range(nrows):
        vi = mat[i, j]
        if vi != 0.0:
            for q in range(q0, qm):
                s[q] += vi * mat[i, q]


@_jit
def _apply(mat, nrows, j, m, s):
    """``mat[i, j+1:m] += mat[i, j] · s[j+1:m]`` (the reflection on the rows it touches)."""
    q0, qm = np.uint64(j + 1), np.uint64(m)
    for i in range(nrows):
        vi = mat[i, j]
        if vi != 0.0:
            for q in range(q0, qm):
                mat[i, q] += vi * s[q]


@_jit
def _reflect(j, rz, prior, n_prior, rows, s):
    """Householder reflection of column ``j`` of ``[R z; P; Φ y]`` (in place).

    ``rz`` is ``[R z]`` (p × p+1, upper), ``prior`` the (upper-triangular) prior block with
    ``n_prior`` rows, ``rows`` the data rows ``[Φ y]``. Column ``j`` is nonzero in row ``j``
    of ``R``, rows ``0…j`` of the prior block and the data rows; the reflection maps it onto
    ``R[j, j]`` and is applied to the columns ``j+1 … p`` (``p``: the right-hand side). Rows
    whose entry in column ``j`` is zero are left alone, so structural zeros (the identity
    columns of the offsets, taken first) cost nothing.
    """
    k = rows.shape[0]
    m = rz.shape[1]
    m_prior = min(j + 1, n_prior)
    x0 = rz[j, j]
    ss = 0.0
    for i in range(m_prior):
        ss += prior[i, j] * prior[i, j]
    for i in range(k):
        ss += rows[i, j] * rows[i, j]
    if ss == 0.0:
        return
    norm = np.sqrt(x0 * x0 + ss)
    alpha = -norm if x0 >= 0.0 else norm
    v0 = x0 - alpha
    # v = x − α e₁ has vᵀv = −2 α v₀: the reflection is I + v vᵀ / (α v₀)
    beta = 1.0 / (alpha * v0)
    q0, qm = np.uint64(j + 1), np.uint64(m)
    for q in range(q0, qm):  # s = vᵀ[columns j+1…], row by row (contiguous, vectorised)
        s[q] = v0 * rz[j, q]
    _accumulate(prior, m_prior, j, m, s)
    _accumulate(rows, k, j, m, s)
    for q in range(q0, qm):
        s[q] *= beta
        rz[j, q] += v0 * s[q]
    _apply(prior, m_prior, j, m, s)
    _apply(rows, k, j, m, s)
    rz[j, j] = alpha


@_jit
def sri_update(state, phi, y, perm, lam, theta):
    """One square-root information update of ``OnlineRLS``, in place; θ into ``theta``.

    Parameters
    ----------
    state : (3p + 1 + k', p + 1), k' ≥ k
        Three blocks of rows, one array so that a call passes few arguments (numba's
        dispatch costs about 0.15 µs per array): ``rz = state[:p]``, ``[R z]`` in the column
        order ``perm``, overwritten with ``[R⁺ z⁺]``; ``rz0 = state[p:2p]``, the prior's
        ``[R₀ R₀θ₀]`` in the same order; ``work = state[2p:]``, the work rows (the prior
        block, the vector of the reflection, the data rows).
    phi, y : (k, p), (k,)
        The sample's rows in the user's column order (not modified).
    perm : (p,) int
        Column ``q`` of the factor is parameter ``perm[q]``.
    lam : float
        Forgetting factor of the step.
    theta : (p,)
        Output θ = R⁺⁻¹ z⁺, in the user's order.

    Returns
    -------
    int
        0, or 1 when a diagonal entry of ``R⁺`` is zero (θ not computed).
    """
    n = state.shape[1] - 1
    rz = state[:n]
    rz0 = state[n : 2 * n]
    work = state[2 * n :]
    k = phi.shape[0]
    prior = work[:n]
    s = work[n]
    rows = work[n + 1 : n + 1 + k]
    for i in range(k):
        for q in range(n):
            rows[i, q] = phi[i, perm[q]]
        rows[i, n] = y[i]
    n_prior = 0
    if lam < 1.0:
        sl = np.sqrt(lam)
        f = np.sqrt(1.0 - lam)
        for i in range(n):
            for q in range(np.uint64(i), np.uint64(n + 1)):
                rz[i, q] *= sl
                prior[i, q] = f * rz0[i, q]
        n_prior = n
    for j in range(n):
        _reflect(j, rz, prior, n_prior, rows, s)
    for i in range(n - 1, -1, -1):  # back substitution R θ = z (θ in s, then unpermuted)
        d = rz[i, i]
        if d == 0.0:
            return 1
        acc = rz[i, n]
        for q in range(i + 1, n):
            acc -= rz[i, q] * s[q]
        s[i] = acc / d
    for q in range(n):
        theta[perm[q]] = s[q]
    return 0


@_jit
def _upper_entry(a, i, j):
    """``A[i, j]`` read on the upper triangle of ``a`` (the lower one is not kept)."""
    return a[i, j] if i <= j else a[j, i]


@_jit
def _scaled_upper(a, perm, d, u):
    """``u = D Pᵀ A P D`` (upper triangle) with ``D = diag(Pᵀ A P)^{-1/2}``; 1 if not SPD."""
    n = a.shape[0]
    for i in range(n):
        v = a[perm[i], perm[i]]
        if not v > 0.0:
            return 1
        d[i] = 1.0 / np.sqrt(v)
    for i in range(n):
        pi = perm[i]
        for q in range(i, n):
            pq = perm[q]
            v = _upper_entry(a, pi, pq)
            u[i, q] = v * d[i] * d[q]
    return 0


@_jit
def _cholesky_upper(u):
    """``u ← U`` with ``UᵀU = u`` (right-looking, on the upper triangle); 1 if not SPD.

    The trailing update skips the rows whose multiplier is zero: with the parameters ordered
    sparsest first, the offsets' rows of ``U`` stay zero outside the diagonal.
    """
    n = u.shape[0]
    for k in range(n):
        piv = u[k, k]
        if not piv > 0.0:
            return 1
        piv = np.sqrt(piv)
        inv = 1.0 / piv
        u[k, k] = piv
        for q in range(k + 1, n):
            u[k, q] *= inv
        for i in range(k + 1, n):
            f = u[k, i]
            if f != 0.0:
                for q in range(i, n):
                    u[i, q] -= f * u[k, q]
    return 0


@_jit
def _upper_inverse(u, x):
    """``x = U⁻¹`` (upper), row by row from the bottom (zero multipliers skipped)."""
    n = u.shape[0]
    for i in range(n - 1, -1, -1):
        inv = 1.0 / u[i, i]
        for q in range(n):
            x[i, q] = 0.0
        x[i, i] = inv
        for k in range(i + 1, n):
            f = u[i, k]
            if f != 0.0:
                f *= inv
                for q in range(k, n):
                    x[i, q] -= f * x[k, q]


@_jit
def _cholesky_solve(a, b, perm, u, x, d, w, theta, var):  # noqa: PLR0913 - compiled kernel
    """θ = A⁻¹ b and ``diag A⁻¹`` by a Jacobi-scaled Cholesky factorisation.

    In the order ``perm``: ``D Pᵀ A P D = UᵀU``, ``X = U⁻¹``, ``P A⁻¹ Pᵀ = D X Xᵀ D``. Only
    the upper triangle of ``a`` is read; ``theta`` and ``var`` are in the parameters' order.
    Returns 0, or 1 when the scaled matrix is not positive definite to rounding.
    """
    n = a.shape[0]
    if _scaled_upper(a, perm, d, u) or _cholesky_upper(u):
        return 1
    _upper_inverse(u, x)
    for i in range(n):  # diag: d_i² ‖X[i, i:]‖²
        acc = 0.0
        for q in range(i, n):
            acc += x[i, q] * x[i, q]
        var[perm[i]] = acc * d[i] * d[i]
    for q in range(n):
        w[q] = 0.0
    for i in range(n):  # w = Xᵀ D Pᵀ b
        bi = d[i] * b[perm[i]]
        for q in range(i, n):
            w[q] += x[i, q] * bi
    for i in range(n):  # θ = P D X w
        acc = 0.0
        for q in range(i, n):
            acc += x[i, q] * w[q]
        theta[perm[i]] = d[i] * acc
    return 0


@_jit
def _diagonal_lead(a, perm):
    """The number q of leading parameters (in the order ``perm``) whose block of ``A`` is
    diagonal: ``A[perm[i], perm[k]] = 0`` exactly for ``i ≠ k < q`` (upper triangle read)."""
    n = a.shape[0]
    for q in range(1, n):
        pq = perm[q]
        for k in range(q):
            pk = perm[k]
            if _upper_entry(a, pk, pq) != 0.0:
                return q
    return n


def _jit_lanes(func):
    # the lane kernels: every division follows a test of its divisor, so numpy's error model
    # (no test of its own, which would keep a loop over lanes from being vectorised) changes
    # no result
    return numba.njit(cache=True, fastmath={"contract"}, error_model="numpy")(func)


#: trajectory rows that :func:`recurse_blocks` solves at once, one per lane of the innermost,
#: vectorised loops of :func:`_lanes_schur` (enough that a loop's remainder costs little; on
#: bench_rls's log, 64 were no faster and 16 slower)
_LANES = 32


@_jit
def _lane_offsets(perm, lanes, src, dst):
    """The flat indices of :func:`_to_lane_at`: entry ``e`` of the upper triangle in the order
    ``perm`` is ``A.flat[src[e]]`` (read on A's upper triangle) and goes to
    ``ap.flat[dst[e] + lane]``; ``src[n(n+1)/2 + i] = perm[i]`` and ``dst[…] = i L`` for ``b``.
    Unsigned, so that the compiled indexing needs no test for negative indices."""
    n = perm.size
    e = 0
    for i in range(n):
        pi = perm[i]
        for j in range(i, n):
            pj = perm[j]
            src[e] = np.uint64(min(pi, pj) * n + max(pi, pj))
            dst[e] = np.uint64((i * n + j) * lanes)
            e += 1
    for i in range(n):
        src[e + i] = np.uint64(perm[i])
        dst[e + i] = np.uint64(i * lanes)


@_jit
def _to_lane_at(a, b, src, dst, ap, bp, lane):
    """Lane ``lane`` of ``ap``, ``bp``: ``A`` and ``b`` in the order of :func:`_lane_offsets`'s
    ``perm`` (upper triangle; ``A`` read on its upper triangle)."""
    af = a.reshape(a.size)
    apf = ap.reshape(ap.size)
    bpf = bp.reshape(bp.size)
    ul = np.uint64(lane)
    nu = src.size - b.size
    for e in range(nu):
        apf[dst[e] + ul] = af[src[e]]
    for e in range(nu, src.size):
        bpf[dst[e] + ul] = b[src[e]]


@_jit_lanes
def _from_lane(ap, bp, perm, lane, a, b):
    """The inverse of :func:`_to_lane_at`: ``a`` (both triangles) and ``b`` from lane ``lane``."""
    n = a.shape[0]
    for i in range(n):
        pi = perm[i]
        b[pi] = bp[i, lane]
        for j in range(i, n):
            pj = perm[j]
            a[pi, pj] = ap[i, j, lane]
            a[pj, pi] = ap[i, j, lane]


@_jit_lanes
def _lanes_positive(x, lo, hi):
    """Whether ``x[lo:hi]`` are all positive (False for NaN)."""
    ulo, uhi = np.uint64(lo), np.uint64(hi)
    for lane in range(ulo, uhi):
        if not x[lane] > 0.0:
            return False
    return True


@_jit_lanes
def _lanes_schur(ap, bp, q, lo, hi, w3, w2, theta, var):  # noqa: C901, PLR0912, PLR0913, PLR0915
    """θ = A⁻¹ b and ``diag A⁻¹`` of the systems in lanes ``lo … hi − 1``, when ``Δ = A[o, o]``
    is diagonal (``o``: the first ``q`` parameters of the factorisation's order).

    Parameters
    ----------
    ap, bp : (p, p, L), (p, L)
        One system per lane, in the order of the factorisation (:func:`_to_lane_at`; upper
        triangle).
    q : int
        The leading diagonal block's size, the same in every lane (:func:`_diagonal_lead`).
    lo, hi : int
        The lanes solved.
    w3, w2 : (4, p, p, L), (8, ≥ max(p, 4), L)
        Work arrays.
    theta, var : (p, L)
        θ and ``diag A⁻¹`` in the order of the factorisation.

    Returns
    -------
    int
        0; 1 when ``Δ`` or the scaled ``S`` of a lane is not positive definite to rounding
        (``theta`` and ``var`` are then not written; the caller solves the lanes one by one,
        and takes the general factorisation for the one that fails again).

    Notes
    -----
    With ``r`` the other parameters and ``C = A[r, o]``, block elimination of ``o`` first
    gives the Schur complement ``S = A[r, r] − C Δ⁻¹ Cᵀ`` and, with ``M = C Δ⁻¹`` and
    ``S⁻¹ = Y Yᵀ`` (``D S D = UᵀU``, ``Y = D U⁻¹``; ``D = diag(S)^{-1/2}``)::

        θ_r = S⁻¹ (b_r − M b_o),       θ_o = Δ⁻¹ b_o − Mᵀ θ_r
        diag P_rr = diag S⁻¹,           diag P_oo = Δ⁻¹ + ‖Yᵀ M‖² (column by column)

    The same elimination as the Cholesky factorisation of ``A`` with ``o`` first, without
    the zero tests and indirect reads of the general factorisation.

    Every step is a loop over the lanes, innermost: the lanes' entries lie side by side, so
    the loops are vectorised, where one system's sums would wait for each multiply-add in
    turn. A lane's numbers do not depend on the others': solved alone (``hi = lo + 1``) or
    with 31 others, a system gets the same bits. The Cholesky factorisation does not skip
    zero multipliers as :func:`_cholesky_upper` does: subtracting ``0 · x`` from a finite
    number leaves it unchanged.
    """
    n = ap.shape[0]
    nr = n - q
    # unsigned lane indices: numba wraps a negative signed index around (a test at every
    # access), which keeps the compiler from vectorising a loop that starts at ``lo``; an
    # unsigned one needs no test (and gives the same bits)
    ulo, uhi = np.uint64(lo), np.uint64(hi)
    cm, mm, u, z = w3[0], w3[1], w3[2], w3[3]  # C, M = C Δ⁻¹, D S D → U → Y, Yᵀ M
    dinv, vec, rhs, d, w, wq, wrow, scratch = (w2[0], w2[1], w2[2], w2[3], w2[4], w2[5],
                                               w2[6], w2[7])
    inv, fk, acc, ss = scratch[0], scratch[1], scratch[2], scratch[3]
    for k in range(q):  # Δ⁻¹ and Δ⁻¹ b_o
        if not _lanes_positive(ap[k, k], lo, hi):
            return 1
        akk, dk, vk, bk = ap[k, k], dinv[k], vec[k], bp[k]
        for lane in range(ulo, uhi):
            dk[lane] = 1.0 / akk[lane]
            vk[lane] = bk[lane] / akk[lane]
    for i in range(nr):  # C, M and the right-hand side b_r − C Δ⁻¹ b_o
        ri, bi = rhs[i], bp[q + i]
        for lane in range(ulo, uhi):
            ri[lane] = bi[lane]
        for k in range(q):
            src, ck, mk, dk, vk = ap[k, q + i], cm[i, k], mm[i, k], dinv[k], vec[k]
            for lane in range(ulo, uhi):
                c = src[lane]
                ck[lane] = c
                mk[lane] = c * dk[lane]
                ri[lane] -= c * vk[lane]
    for i in range(nr):  # S = A[r, r] − C Mᵀ (upper)
        for j in range(i, nr):
            uij, src = u[i, j], ap[q + i, q + j]
            for lane in range(ulo, uhi):
                uij[lane] = src[lane]
            for k in range(q):
                ci, mj = cm[i, k], mm[j, k]
                for lane in range(ulo, uhi):
                    uij[lane] -= ci[lane] * mj[lane]
    for i in range(nr):  # D = diag(S)^{-1/2}, u = D S D
        if not _lanes_positive(u[i, i], lo, hi):
            return 1
        di, uii = d[i], u[i, i]
        for lane in range(ulo, uhi):
            di[lane] = 1.0 / np.sqrt(uii[lane])
    for i in range(nr):
        for j in range(i, nr):
            uij, di, dj = u[i, j], d[i], d[j]
            for lane in range(ulo, uhi):
                uij[lane] *= di[lane] * dj[lane]
    for k in range(nr):  # U with UᵀU = u (right-looking, upper)
        ukk = u[k, k]
        if not _lanes_positive(ukk, lo, hi):
            return 1
        for lane in range(ulo, uhi):
            piv = np.sqrt(ukk[lane])
            ukk[lane] = piv
            inv[lane] = 1.0 / piv
        for c in range(k + 1, nr):
            ukc = u[k, c]
            for lane in range(ulo, uhi):
                ukc[lane] *= inv[lane]
        for i in range(k + 1, nr):
            f = u[k, i]
            for c in range(i, nr):
                uic, ukc = u[i, c], u[k, c]
                for lane in range(ulo, uhi):
                    uic[lane] -= f[lane] * ukc[lane]
    for i in range(nr - 1, -1, -1):  # u ← U⁻¹ row by row from the bottom, then D U⁻¹
        uii = u[i, i]
        for lane in range(ulo, uhi):
            inv[lane] = 1.0 / uii[lane]
        for c in range(i + 1, nr):
            wc, uic = wrow[c], u[i, c]
            for lane in range(ulo, uhi):
                wc[lane] = uic[lane]
                uic[lane] = 0.0
        for lane in range(ulo, uhi):
            uii[lane] = inv[lane]
        for k in range(i + 1, nr):
            wk = wrow[k]
            for lane in range(ulo, uhi):
                fk[lane] = wk[lane] * inv[lane]
            for c in range(k, nr):
                uic, ukc = u[i, c], u[k, c]
                for lane in range(ulo, uhi):
                    uic[lane] -= fk[lane] * ukc[lane]
    for i in range(nr):
        di = d[i]
        for c in range(i, nr):
            uic = u[i, c]
            for lane in range(ulo, uhi):
                uic[lane] *= di[lane]
    for c in range(nr):  # θ_r = Y Yᵀ rhs and diag P_rr = ‖Y[i]‖²
        wc = w[c]
        for lane in range(ulo, uhi):
            wc[lane] = 0.0
    for i in range(nr):
        ri = rhs[i]
        for c in range(i, nr):
            wc, yic = w[c], u[i, c]
            for lane in range(ulo, uhi):
                wc[lane] += yic[lane] * ri[lane]
    for i in range(nr):
        for lane in range(ulo, uhi):
            acc[lane] = 0.0
            ss[lane] = 0.0
        for c in range(i, nr):
            yic, wc = u[i, c], w[c]
            for lane in range(ulo, uhi):
                acc[lane] += yic[lane] * wc[lane]
                ss[lane] += yic[lane] * yic[lane]
        th, vv = theta[q + i], var[q + i]
        for lane in range(ulo, uhi):
            th[lane] = acc[lane]
            vv[lane] = ss[lane]
    for c in range(nr):  # Z = Yᵀ M
        for k in range(q):
            zck = z[c, k]
            for lane in range(ulo, uhi):
                zck[lane] = 0.0
    for i in range(nr):
        for c in range(i, nr):
            f = u[i, c]
            for k in range(q):
                zck, mik = z[c, k], mm[i, k]
                for lane in range(ulo, uhi):
                    zck[lane] += f[lane] * mik[lane]
    for k in range(q):  # θ_o = Δ⁻¹ b_o − Mᵀ θ_r;  diag P_oo = Δ⁻¹ + Σ_c Z[c, k]²
        wqk, dk = wq[k], dinv[k]
        for lane in range(ulo, uhi):
            wqk[lane] = dk[lane]
    for i in range(nr):
        th = theta[q + i]
        for k in range(q):
            vk, mik, zik, wqk = vec[k], mm[i, k], z[i, k], wq[k]
            for lane in range(ulo, uhi):
                vk[lane] -= mik[lane] * th[lane]
                wqk[lane] += zik[lane] * zik[lane]
    for k in range(q):
        th, vv, vk, wqk = theta[k], var[k], vec[k], wq[k]
        for lane in range(ulo, uhi):
            th[lane] = vk[lane]
            vv[lane] = wqk[lane]
    return 0


@_jit
def _solve_lanes(ap, bp, qs, nl, perm, lw, out_theta, out_var, row):  # noqa: PLR0913
    """θ and ``diag P`` of the ``nl`` systems in the lanes into ``out_*[row : row + nl]``.

    All at once by :func:`_lanes_schur` when every lane has the same diagonal lead
    ``q ≥ 2``; otherwise, or when a pivot of a lane is not positive, lane by lane: by
    :func:`_lanes_schur` on the lane alone, else by the general factorisation
    (:func:`_cholesky_solve`) of the system rebuilt from its lane. Returns 1 when a system is
    not positive definite to rounding.
    """
    w3, w2, th_l, var_l, a, b, u, xi, d, w = lw
    whole = qs[0] >= 2
    for lane in range(nl):
        whole = whole and qs[lane] == qs[0]
    lane = 0
    while lane < nl:
        # one call of _lanes_schur in this function: numba's compiler inlines every call
        # site, and each copy of its vectorised loops would cost seconds of compilation
        lo, hi = (0, nl) if whole else (lane, lane + 1)
        if qs[lo] >= 2 and _lanes_schur(ap, bp, qs[lo], lo, hi, w3, w2, th_l, var_l) == 0:
            _from_lanes(th_l, var_l, perm, lo, hi, out_theta, out_var, row)
        elif whole:
            whole = False  # lane by lane
            continue
        else:
            _from_lane(ap, bp, perm, lane, a, b)
            if _cholesky_solve(a, b, perm, u, xi, d, w, out_theta[row + lane],
                               out_var[row + lane]):
                return 1
        lane = hi
    return 0


@_jit
def _from_lanes(th_l, var_l, perm, lo, hi, out_theta, out_var, row):  # noqa: PLR0913
    """Lanes ``lo … hi − 1`` of θ and ``diag P`` into rows ``row + lane``, in the parameters'
    order."""
    for lane in range(lo, hi):
        th, v = out_theta[row + lane], out_var[row + lane]
        for i in range(th_l.shape[0]):
            th[perm[i]] = th_l[i, lane]
            v[perm[i]] = var_l[i, lane]


@_jit
def supports(phi, cols, counts):
    """The columns that are nonzero in row ``i`` of any sample: ``cols[i, :counts[i]]``.

    ``cols[i, counts[i]:]`` lists the other columns (zero in every sample of ``phi``).
    """
    t, nr, p = phi.shape
    seen = np.zeros((nr, p), dtype=np.bool_)
    for j in range(t):
        for i in range(nr):
            for q in range(p):
                if phi[j, i, q] != 0.0:
                    seen[i, q] = True
    for i in range(nr):
        m = 0
        for q in range(p):
            if seen[i, q]:
                cols[i, m] = q
                m += 1
        counts[i] = m
        for q in range(p):
            if not seen[i, q]:
                cols[i, m] = q
                m += 1


@_jit
def _gram_tiles(xw, x, n, m, mc, g):
    """``g[a, c] = Σ_j xw[j, a] x[j, c]`` for ``a < m`` and ``a ≤ c < mc`` (tiles of four).

    Four independent sums per pass keep the tile in registers; ``x`` has at least ``mc + 3``
    columns (what lies beyond ``mc`` only fills unused entries of ``g``).
    """
    for a in range(m):
        c = a
        while c < mc:
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            for j in range(n):
                v = xw[j, a]
                s0 += v * x[j, c]
                s1 += v * x[j, c + 1]
                s2 += v * x[j, c + 2]
                s3 += v * x[j, c + 3]
            g[a, c] = s0
            g[a, c + 1] = s1
            g[a, c + 2] = s2
            g[a, c + 3] = s3
            c += 4


@_jit
def _offsets(cols, counts, p, off, pairs):
    """Flat indices of the supports: ``off[i, a] = i p + cols[i, a]`` (into a sample's rows),
    and ``pairs[i, a, c] = cols[i, a] p + cols[i, c]`` (into ``S``) for ``a ≤ c < counts[i]``.

    Unsigned, so that the compiled indexing needs no test for negative indices.
    """
    nr = cols.shape[0]
    for i in range(nr):
        for a in range(p):
            off[i, a] = np.uint64(i * p + cols[i, a])
        for a in range(counts[i]):
            for c in range(a, counts[i]):
                pairs[i, a, c] = np.uint64(cols[i, a] * p + cols[i, c])


@_jit
def _block_weights(ell, j0, n, wts):
    """``wts[j] = exp(Σ_{i>j} ℓ_i)`` over samples j0…j0+n−1 (1 for the last); returns
    ``Σ_j ℓ_j``, the log of the block's ``W``. Summed from the block's end back."""
    logw = 0.0
    for jj in range(n - 1, -1, -1):
        wts[jj] = np.exp(logw) if logw != 0.0 else 1.0
        logw += ell[j0 + jj]
    return logw


@_jit
def _block_weighting(ell, j0, n, wts):
    """:func:`_block_weights` and whether every weight is 1 (no forgetting in the block)."""
    unweighted = True
    for jj in range(n):
        if ell[j0 + jj] != 0.0:
            unweighted = False
    return _block_weights(ell, j0, n, wts), unweighted


@_jit
def _gather_block(flat, y, j0, n, counts, off, unweighted, wts, xw, x):  # noqa: PLR0913
    """Row ``i`` of samples j0…j0+n−1 on its support into ``x[i]`` (n × m, the measurement as
    column m) and ``xw[i] = w x[i]``, in one pass over each sample's numbers. Returns True
    when an entry outside a support is nonzero (or NaN)."""
    p = flat.shape[1] // x.shape[0]
    nr = x.shape[0]
    bad = 0.0
    for jj in range(n):
        row = flat[j0 + jj]
        for i in range(nr):
            m = counts[i]
            xi = x[i, jj]
            for a in range(m):
                xi[a] = row[off[i, a]]
            # the other columns must be zero (in the same cache lines: no extra traffic)
            for a in range(m, p):
                bad += abs(row[off[i, a]])
            xi[m] = y[j0 + jj, i]  # the measurement as column m: its products are Φᵀy
            if not unweighted:
                w = wts[jj]
                xwi = xw[i, jj]
                for a in range(m):
                    xwi[a] = w * xi[a]
    return bad != 0.0


@_jit
def _block_sums(flat, y, ell, j0, n, cols, counts, off, pairs, s, bv, wts, g, xw, x):  # noqa: PLR0913
    """``S = Σ_j w_j Φ_jᵀΦ_j`` (upper triangle) and ``Σ_j w_j Φ_jᵀy_j`` of samples j0…j0+n−1.

    ``w_j = exp(Σ_{i>j} ℓ_i)`` over the block; returns ``Σ_j ℓ_j`` (the log of ``W``), or NaN
    when an entry outside a row's support is nonzero. ``flat`` holds each sample's rows end
    to end (T, r p). One pass over the block's samples gathers row ``i`` of every sample on
    its support into ``x[i]`` (n × m, the measurement as column m; ``xw[i] = w x[i]``); the
    Gram of each row is then computed by :func:`_gram_tiles` and added into ``S``.
    """
    p = s.shape[0]
    nr = x.shape[0]
    sf = s.reshape(p * p)
    for i in range(p):
        bv[i] = 0.0
        for q in range(i, p):
            s[i, q] = 0.0
    logw, unweighted = _block_weighting(ell, j0, n, wts)
    if _gather_block(flat, y, j0, n, counts, off, unweighted, wts, xw, x):
        return np.nan
    for i in range(nr):
        m = counts[i]
        _gram_tiles(x[i] if unweighted else xw[i], x[i], n, m, m + 1, g)
        ci = cols[i]
        pi = pairs[i]
        for a in range(m):
            bv[ci[a]] += g[a, m]
            for c in range(a, m):
                sf[pi[a, c]] += g[a, c]
    return logw


def _jit_dots(func):
    # the dot products of the shared Gram matrix (_shared_dots): ``reassoc`` lets the compiler
    # split each sum over the block's rows into vector lanes (partial sums added at the end),
    # which is the only reordering of a sum in this module
    return numba.njit(cache=True, fastmath={"contract", "reassoc"})(func)


#: a uint64 with every bit set: the mask of an entry that must be zero (_shared_layout)
_ALL_BITS = np.uint64(0xFFFFFFFFFFFFFFFF)


@_jit
def _shared_layout(cols, counts, p, sh, pc, zbits):
    """The shared columns ``sh[:ms]`` (ascending), each row's private column ``pc[i]`` (−1:
    none) and the mask of the entries that must be zero; returns ``ms``.

    A row's private column is the first column of its support that no other row uses (a
    stacked-model row: its own offset); the shared columns are all the other columns of any
    support. ``zbits[i, q]`` has every bit set where column ``q`` is outside row ``i``'s
    support, none inside.
    """
    nr = cols.shape[0]
    use = np.zeros(p, dtype=np.int64)
    for i in range(nr):
        for a in range(counts[i]):
            use[cols[i, a]] += 1
    private = np.zeros(p, dtype=np.bool_)
    for i in range(nr):
        pc[i] = -1
        for a in range(counts[i]):
            q = cols[i, a]
            if use[q] == 1:
                pc[i] = q
                private[q] = True
                break
        for q in range(p):
            zbits[i, q] = _ALL_BITS
        for a in range(counts[i]):
            zbits[i, cols[i, a]] = np.uint64(0)
    ms = 0
    for q in range(p):
        if use[q] > 0 and not private[q]:
            sh[ms] = q
            ms += 1
    return ms


@_jit
def _gather_shared(phi, bits, y, j0, n, sh, ms, pc, zbits, xt):  # noqa: PLR0913
    """Samples j0…j0+n−1 into ``xt`` (ms + 2, n r), one column per row ``k = jj r + i``: the
    shared columns, the measurement (row ms) and the private column's entry (row ms + 1).
    Returns True when an entry outside its row's support is nonzero (or NaN).

    The test ORs the entries' bits (sign shifted out, so −0.0 passes) under ``zbits``: integer
    operations that the compiler vectorises, where a sum of absolute values waits for each
    addition in turn.
    """
    nr = phi.shape[1]
    p = phi.shape[2]
    one = np.uint64(1)
    bad = np.uint64(0)
    for jj in range(n):
        for i in range(nr):
            row = phi[j0 + jj, i]
            rb = bits[j0 + jj, i]
            m = zbits[i]
            for q in range(p):
                bad |= (rb[q] << one) & m[q]
            k = jj * nr + i
            for a in range(ms):
                xt[a, k] = row[sh[a]]
            xt[ms, k] = y[j0 + jj, i]
            xt[ms + 1, k] = row[pc[i]] if pc[i] >= 0 else 0.0
    return bad != 0


@_jit_dots
def _shared_dots(xw, x, nk, w, g):
    """``g[a, c] = Σ_k xw[a, k] x[c, k]`` for ``a ≤ c < w`` in tiles of 2 × 2 (``xw`` and ``x``
    have at least ``w + 1`` rows; the tiles' extra entries are not used)."""
    for a in range(0, w, 2):
        xa0 = xw[a]
        xa1 = xw[a + 1]
        for c in range(a, w, 2):
            xc0 = x[c]
            xc1 = x[c + 1]
            s00 = 0.0
            s01 = 0.0
            s10 = 0.0
            s11 = 0.0
            for k in range(nk):
                u0 = xa0[k]
                u1 = xa1[k]
                v0 = xc0[k]
                v1 = xc1[k]
                s00 += u0 * v0
                s01 += u0 * v1
                s10 += u1 * v0
                s11 += u1 * v1
            g[a, c] = s00
            g[a, c + 1] = s01
            g[a + 1, c] = s10
            g[a + 1, c + 1] = s11


@_jit
def _shared_cross(xw, x, n, nr, w, po, cross):
    """``cross[a, i] = Σ_jj xw[a, jj r + i] x[po, jj r + i]`` for ``a < w``: each row's
    private entry times its shared entries, measurement and private entry (the innermost
    loop runs over the rows ``i``, side by side in memory)."""
    unr = np.uint64(nr)  # unsigned: see _lanes_schur
    for a in range(w):
        ca = cross[a]
        for i in range(nr):
            ca[i] = 0.0
        xa = xw[a]
        xp = x[po]
        for jj in range(n):
            k0 = np.uint64(jj * nr)
            for i in range(unr):
                ca[i] += xa[k0 + i] * xp[k0 + i]


@_jit
def _shared_put(g, cross, sh, ms, pc, s, bv):
    """The block's ``S`` (upper triangle) and ``b`` from the shared Gram ``g`` and the private
    products ``cross``."""
    p = s.shape[0]
    for i in range(p):
        bv[i] = 0.0
        for q in range(i, p):
            s[i, q] = 0.0
    for a in range(ms):
        sa = sh[a]
        bv[sa] = g[a, ms]
        for c in range(a, ms):
            s[sa, sh[c]] = g[a, c]
    for i in range(pc.size):
        q = pc[i]
        if q < 0:
            continue
        s[q, q] = cross[ms + 1, i]
        bv[q] = cross[ms, i]
        for a in range(ms):
            sa = sh[a]
            if sa < q:
                s[sa, q] = cross[a, i]
            else:
                s[q, sa] = cross[a, i]


@_jit
def _block_sums_shared(phi, y, ell, n, sh, ms, pc, zbits, s_out, b_out, logw_out):  # noqa: PLR0913
    """:func:`block_sums` by the Gram matrix of the shared columns over all the block's rows."""
    t, nr, _ = phi.shape
    bits = phi.view(np.uint64)
    nk = n * nr
    w = ms + 2  # the shared columns, the measurement, the private entry
    xt = np.zeros((w + 1, nk))  # one spare row for the 2 × 2 tiles
    xw = np.zeros((w + 1, nk))
    g = np.zeros((w + 1, w + 1))
    cross = np.empty((w, nr))
    wts = np.empty(n)
    for blk in range(t // n):
        j0 = blk * n
        logw, unweighted = _block_weighting(ell, j0, n, wts)
        if _gather_shared(phi, bits, y, j0, n, sh, ms, pc, zbits, xt):
            return -2
        src = xt
        if not unweighted:
            for a in range(w):
                xa, xwa = xt[a], xw[a]
                for jj in range(n):
                    wj = wts[jj]
                    for i in range(nr):
                        xwa[jj * nr + i] = wj * xa[jj * nr + i]
            src = xw
        _shared_dots(src, xt, nk, ms + 1, g)
        _shared_cross(src, xt, n, nr, w, ms + 1, cross)
        _shared_put(g, cross, sh, ms, pc, s_out[blk], b_out[blk])
        logw_out[blk] = logw
    return 0


#: how many more multiply-adds the shared Gram may take than the rows' own Grams (see
#: block_sums): its sums run in vector lanes. ``python benchmarks/bench_rls.py`` times both
#: ways on the models' rows ("block sums, the two ways"): the shared Gram was the faster at
#: a ratio of 1.7 (net, single with offsets) and the slower at 2.2 (single without)
_SHARED_FACTOR = 2


@_jit
def _block_sums_rows(phi, y, ell, n, cols, counts, s_out, b_out, logw_out):  # noqa: PLR0913
    """:func:`block_sums` on every row's own support."""
    t, nr, p = phi.shape
    flat = phi.reshape(t, nr * p)
    off = np.empty((nr, p), dtype=np.uint64)
    pairs = np.zeros((nr, p, p), dtype=np.uint64)
    _offsets(cols, counts, p, off, pairs)
    wts = np.empty(n)
    g = np.empty((p + 5, p + 5))
    xw = np.zeros((nr, n, p + 5))
    x = np.zeros((nr, n, p + 5))
    for blk in range(t // n):
        logw = _block_sums(flat, y, ell, blk * n, n, cols, counts, off, pairs, s_out[blk],
                           b_out[blk], wts, g, xw, x)
        if np.isnan(logw):
            return -2
        logw_out[blk] = logw
    return 0


@_jit
def _multiply_adds(ms, counts):
    """The multiply-adds per sample of :func:`block_sums`' two ways: the Gram of the ``ms``
    shared columns (and the measurement) over all the rows, and every row's own Gram on its
    support of ``counts[i]`` columns."""
    own = 0
    for i in range(counts.size):
        own += (counts[i] + 1) * (counts[i] + 2) // 2
    return (ms + 1) * (ms + 2) // 2 * counts.size, own


@_jit_nogil
def block_sums(phi, y, ell, n, cols, counts, s_out, b_out, logw_out):  # noqa: PLR0913
    """The sums of every block of ``n`` samples (block ``k``: samples ``k n … (k+1) n − 1``).

    Parameters
    ----------
    phi, y, ell : (T, r, p), (T, r), (T,)
        Whitened rows, measurements and ``ln λ`` of every sample (``T`` a multiple of ``n``;
        ``phi`` C-contiguous).
    n : int
        Samples per block.
    cols, counts : (r, p), (r,) int
        The support of every row (:func:`supports`), e.g. of the first samples.
    s_out, b_out, logw_out : (K, p, p), (K, p), (K,)
        ``S = Σ_j w_j Φ_jᵀΦ_j`` (upper triangle), ``Σ_j w_j Φ_jᵀy_j`` and ``Σ_j ln λ_j`` of
        block ``k`` at index ``k``.

    Returns
    -------
    int
        0; −2 when a sample has a nonzero entry outside its row's support.

    Notes
    -----
    Two ways to the same sums, chosen from the supports by their multiply-adds per sample.
    When the rows share most of their columns and each has at most one of its own (the
    stacked and net models: the ten inertial parameters and the row's offset), the Gram
    matrix of the shared columns is one matrix over all the block's rows,
    ``G = Σ_k x_k x_kᵀ`` (``k`` over the n r rows, the measurement as one more column), each
    entry a dot product over rows that lie side by side in memory (vectorised); the private
    column adds its products with the row's own entries. Otherwise every row's Gram matrix
    is taken on its own support (:func:`_gram_tiles`).

    Each block's sums depend on its own samples alone, so any batch of blocks can be summed
    apart (without the GIL: the replay sums a batch while a worker thread solves the one
    before); :func:`recurse_blocks` then takes them in order.
    """
    t, nr, p = phi.shape
    sh = np.empty(p, dtype=np.int64)
    pc = np.empty(nr, dtype=np.int64)
    zbits = np.empty((nr, p), dtype=np.uint64)
    ms = _shared_layout(cols, counts, p, sh, pc, zbits)
    shared, own = _multiply_adds(ms, counts)
    if shared <= _SHARED_FACTOR * own:
        return _block_sums_shared(phi, y, ell, n, sh, ms, pc, zbits, s_out, b_out, logw_out)
    return _block_sums_rows(phi, y, ell, n, cols, counts, s_out, b_out, logw_out)


@_jit_nogil
def block_stats(u, y, ell, n, out, logw_out):  # noqa: C901 - one pass, written out
    """The weighted moments of the basis functions of every block of ``n`` samples.

    Parameters
    ----------
    u, y, ell : (T, b), (T, r), (T,)
        Basis functions of the regressor rows (:meth:`~loadid_cli.models.LinearModel.
        basis_functions`), whitened measurements and ``ln λ`` of every sample (``T`` a
        multiple of ``n``).
    n : int
    out : (K, b(b+1)/2 + b r + b + r + 1)
        Block ``k``'s ``Σ_j w_j u_j u_jᵀ`` (upper triangle, row by row), ``Σ_j w_j u_j y_jᵀ``
        (row by row), ``Σ_j w_j u_j``, ``Σ_j w_j y_j`` and ``Σ_j w_j``, with the weights of
        :func:`block_sums`.
    logw_out : (K,)
        ``Σ_j ln λ_j`` of every block.

    Notes
    -----
    Every regressor row is a linear map of ``u`` and a constant (the offsets), so the block
    sums of :func:`block_sums` are linear maps of these moments
    (``recursive._BasisSums``): ``b(b+1)/2 + b r + b + r + 1`` = 247 numbers a block for
    twelve functions and two sensors, against 22 × 22 + 22 of the sums, and the regressor
    rows (2112 bytes a sample) are never written.
    """
    nb = u.shape[1]
    r = y.shape[1]
    nu = nb * (nb + 1) // 2
    ov = nu
    osu = ov + nb * r
    osy = osu + nb
    osw = osy + r
    unb, ur = np.uint64(nb), np.uint64(r)
    wts = np.empty(n)
    for blk in range(u.shape[0] // n):
        o = out[blk]
        for i in range(o.shape[0]):
            o[i] = 0.0
        j0 = blk * n
        logw = _block_weights(ell, j0, n, wts)
        for jj in range(n):
            w = wts[jj]
            uk = u[j0 + jj]
            yk = y[j0 + jj]
            idx = 0
            for a in range(nb):
                wa = w * uk[a]
                # o[idx + c − a] for c = a … nb − 1, by unsigned indices (see _lanes_schur)
                base = np.uint64(idx - a)
                for c in range(np.uint64(a), unb):
                    o[base + c] += wa * uk[c]
                idx += nb - a
                at = np.uint64(ov + a * r)
                for q in range(ur):
                    o[at + q] += wa * yk[q]
                o[osu + a] += wa
            for q in range(r):
                o[osy + q] += w * yk[q]
            o[osw] += w
        logw_out[blk] = logw
    return 0


@_jit_nogil
def recurse_blocks(s_blk, b_blk, logw_blk, first_block, every, perm,  # noqa: PLR0913
                   a, b, a0, b0, out_theta, out_var):
    """The block recursion of ``_BlockReplay`` (``reset='none'``) on the blocks' sums, compiled.

    Parameters
    ----------
    s_blk, b_blk, logw_blk : (K, p, p), (K, p), (K,)
        The sums of K consecutive blocks (:func:`block_sums`).
    first_block : int
        Global index of the first block (the trajectory rows are blocks ``g % every == 0``).
    every : int
    perm : (p,) int
        Order of the parameters in the factorisations (sparsest columns first).
    a, b : (p, p), (p,)
        Information and information vector, updated in place (full symmetric ``a``).
    a0, b0 : (p, p), (p,)
        The prior's information and ``A₀ θ₀``.
    out_theta, out_var : (rows, p)
        θ and ``diag P`` of the trajectory rows of these blocks, in order.

    Returns
    -------
    int
        The number of rows written; −1 when an information matrix was not positive definite
        to rounding (the caller then takes the numpy path).
    """
    p = a.shape[0]
    # the rows' systems are copied into lanes and solved _LANES at a time (_solve_lanes): the
    # leading diagonal block (the offsets, whose rows are the identity) first; the general
    # factorisation when there is none, or rounding made S indefinite
    ap = np.empty((p, p, _LANES))
    bp = np.empty((p, _LANES))
    qs = np.empty(_LANES, dtype=np.int64)
    lw = (np.empty((4, p, p, _LANES)), np.empty((8, max(p, 4), _LANES)), np.empty((p, _LANES)),
          np.empty((p, _LANES)), np.empty((p, p)), np.empty(p), np.empty((p, p)),
          np.empty((p, p)), np.empty(p), np.empty(p))
    src = np.empty(p * (p + 1) // 2 + p, dtype=np.uint64)
    dst = np.empty_like(src)
    _lane_offsets(perm, _LANES, src, dst)
    row = 0
    nl = 0
    last = s_blk.shape[0] - 1
    for blk in range(last + 1):
        _accumulate_block(s_blk[blk], b_blk[blk], logw_blk[blk], a, b, a0, b0)
        if (first_block + blk) % every == 0:
            qs[nl] = _diagonal_lead(a, perm)
            _to_lane_at(a, b, src, dst, ap, bp, nl)
            nl += 1
        # one call site (see _solve_lanes): a full group, or what is left at the end
        if nl == _LANES or (blk == last and nl):
            if _solve_lanes(ap, bp, qs, nl, perm, lw, out_theta, out_var, row):
                return -1
            row += nl
            nl = 0
    _fill_lower(a)
    return row


@_jit
def _accumulate_block(s, bv, logw, a, b, a0, b0):
    """``A ← W A + (1 − W) A₀ + S`` and ``b ← W b + (1 − W) b₀ + Σ w Φᵀy`` (upper triangle)."""
    p = a.shape[0]
    up = np.uint64(p)  # unsigned: see _lanes_schur
    if logw == 0.0:
        for i in range(p):
            b[i] += bv[i]
            for q in range(np.uint64(i), up):
                a[i, q] += s[i, q]
    else:
        wb = np.exp(logw)
        for i in range(p):
            b[i] = wb * b[i] + (1.0 - wb) * b0[i] + bv[i]
            for q in range(np.uint64(i), up):
                a[i, q] = wb * a[i, q] + (1.0 - wb) * a0[i, q] + s[i, q]


@_jit
def _fill_lower(a):
    """The lower triangle from the upper one (for the caller)."""
    p = a.shape[0]
    for i in range(p):
        for q in range(i + 1, p):
            a[q, i] = a[i, q]


@_jit
def accumulate_blocks(s_blk, b_blk, logw_blk, a, b, a0, b0):
    """The recursion of :func:`recurse_blocks` through K blocks without the solves.

    ``a`` and ``b`` are updated in place by the same operations, in the same order, so that
    :func:`recurse_blocks` started from the state before these blocks gives θ and ``diag P``
    at their trajectory rows (on another thread) and the same state after them.
    """
    for blk in range(s_blk.shape[0]):
        _accumulate_block(s_blk[blk], b_blk[blk], logw_blk[blk], a, b, a0, b0)
    _fill_lower(a)


def warm_up() -> None:
    """Load one cached kernel (with the replay's argument types) on tiny arrays.

    The first kernel that a process loads sets up numba's compiler target, about 0.2 s of
    Python (its registries of implementations); :func:`~.recursive.preload_kernels` has it
    done beside the reading of a log.
    """
    p = 2
    accumulate_blocks(np.zeros((1, p, p)), np.zeros((1, p)), np.zeros(1), np.eye(p),
                      np.zeros(p), np.eye(p), np.zeros(p))
