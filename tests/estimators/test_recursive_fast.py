"""The compiled RLS kernels (numba) against the numpy reference path they replace."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from loadid_cli.errors import OptionError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.recursive import (
    OnlineRLS,
    RecursiveLeastSquares,
    Trajectory,
    replay_arrays,
)
from tests.helpers.payload_change import thesis_sim

pytest.importorskip("numba")


def _stacked_like(rng, t, r=12, q=10):
    """Rows like the stacked model's: ``q`` dense columns, then the identity of the offsets."""
    phi = np.zeros((t, r, q + r))
    phi[:, :, :q] = rng.normal(size=(t, r, q)) * rng.uniform(0.1, 10.0, size=q)
    phi[:, :, q:] = np.eye(r) * rng.uniform(0.5, 2.0, size=r)
    theta = rng.normal(size=q + r)
    y = np.einsum("trp,p->tr", phi, theta) + 0.1 * rng.normal(size=(t, r))
    return phi, y


def _rel(a, b, floor):
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))


@pytest.mark.parametrize("lam", [1.0, 0.97])
@pytest.mark.parametrize("p0", ["scalar", "vector", "matrix"])
def test_online_update_agrees_with_the_reference(rng, lam, p0):
    phi, y = _stacked_like(rng, 400)
    p = phi.shape[2]
    prior = {"scalar": 50.0, "vector": rng.uniform(1.0, 100.0, size=p),
             "matrix": np.eye(p) * 20.0 + 0.5}[p0]
    theta0 = rng.normal(size=p)
    fast = OnlineRLS(p, forgetting=lam, theta0=theta0, p0=prior, fast=True)
    ref = OnlineRLS(p, forgetting=lam, theta0=theta0, p0=prior, fast=False)
    for k in range(phi.shape[0]):
        out_f = fast.update(phi[k], y[k])
        out_r = ref.update(phi[k], y[k])
        if k % 97 == 0:
            assert _rel(out_f, out_r, 1e-6) < 1e-10
    assert _rel(fast.theta, ref.theta, 1e-6) < 1e-10
    cov_r = ref.covariance
    assert _rel(fast.covariance, cov_r, 1e-6 * np.max(np.abs(cov_r))) < 1e-10
    np.testing.assert_allclose(fast.information, ref.information, rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(ref.information)))
    assert fast.n_updates == ref.n_updates == phi.shape[0]


def test_online_fast_path_permutes_internally_but_reads_in_parameter_order(rng):
    """The factor is kept sparsest-column first; R and z read back in the user's order."""
    phi, y = _stacked_like(rng, 50)
    p = phi.shape[2]
    fast = OnlineRLS(p, forgetting=0.99, p0=10.0, fast=True)
    ref = OnlineRLS(p, forgetting=0.99, p0=10.0, fast=False)
    for k in range(phi.shape[0]):
        fast.update(phi[k], y[k])
        ref.update(phi[k], y[k])
    assert not np.array_equal(fast._fs.perm, np.arange(p))  # the offsets' columns first
    r = fast.sqrt_information
    assert np.allclose(r, np.triu(r))
    np.testing.assert_allclose(r.T @ r, ref.information, rtol=1e-10,
                               atol=1e-12 * np.max(np.abs(ref.information)))
    # θ = R⁻¹ z in the parameters' order
    np.testing.assert_allclose(np.linalg.solve(fast._r, fast._z), ref.theta, rtol=1e-9)


def test_online_update_takes_any_array_like_the_checked_path(rng):
    """``OnlineRLS.update`` goes straight to the kernel only for C-contiguous float64 arrays
    of the right shapes; other inputs (Fortran order, strided views, float32, lists, one row
    as (p,), more rows than before, a λ of the step) go through the checks and the same
    update, and bad shapes are still refused."""
    phi, y = _stacked_like(rng, 60)
    p = phi.shape[2]
    fast = OnlineRLS(p, forgetting=0.98, p0=10.0, fast=True)
    ref = OnlineRLS(p, forgetting=0.98, p0=10.0, fast=False)
    variants = (
        lambda a, b: (a, b),
        lambda a, b: (np.asfortranarray(a), b),
        lambda a, b: (np.repeat(a, 2, axis=1)[:, ::2], b),
        lambda a, b: (a.astype(np.float32), b.astype(np.float32)),
        lambda a, b: (a.tolist(), b.tolist()),
        lambda a, b: (a[0], b[:1]),
    )
    for k in range(phi.shape[0]):
        a, b = variants[k % len(variants)](phi[k], y[k])
        out_f = fast.update(a, b)
        out_r = ref.update(a, b)
        assert _rel(out_f, out_r, 1e-6) < 1e-10
    two = np.concatenate([phi[0], phi[1]]), np.concatenate([y[0], y[1]])  # 24 rows: new room
    assert _rel(fast.update(*two), ref.update(*two), 1e-6) < 1e-10
    assert _rel(fast.update(phi[2], y[2], forgetting=0.9),
                ref.update(phi[2], y[2], forgetting=0.9), 1e-6) < 1e-10
    assert fast.n_updates == ref.n_updates == phi.shape[0] + 2
    with pytest.raises(OptionError, match="phi must be"):
        fast.update(phi[0][:, :-1], y[0])
    with pytest.raises(OptionError, match="phi must be"):
        fast.update(phi[0], y[0][:-1])


def test_online_update_many_reset_and_single_rows(rng):
    phi, y = _stacked_like(rng, 120, r=3, q=4)
    p = phi.shape[2]
    fast = OnlineRLS(p, forgetting=0.95, p0=3.0, fast=True)
    ref = OnlineRLS(p, forgetting=0.95, p0=3.0, fast=False)
    for est in (fast, ref):
        est.update_many(phi[:50], y[:50])
        est.update(phi[50, 0], y[50, 0])  # one row given as shape (p,)
        est.reset(p0=np.arange(1.0, p + 1))
        est.update_many(phi[51:], y[51:])
    assert _rel(fast.theta, ref.theta, 1e-6) < 1e-10
    np.testing.assert_allclose(fast.covariance, ref.covariance, rtol=1e-9, atol=1e-14)
    assert fast.n_updates == ref.n_updates


def _chunks(phi, y, sizes):
    t = np.arange(phi.shape[0]) * 1e-3
    at = 0
    for n in sizes:
        yield t[at : at + n], phi[at : at + n], y[at : at + n]
        at += n


@pytest.mark.parametrize("kwargs", [{}, {"forgetting": 0.999}, {"memory": 0.5}])
@pytest.mark.parametrize("block, every", [(10, 1), (7, 3), (1, 5)])
def test_replay_kernel_agrees_with_the_reference(rng, kwargs, block, every):
    """Chunks that cut blocks, a row whose support changes mid-log, every setting of λ."""
    phi, y = _stacked_like(rng, 2500)
    phi[1800:, 0, 5] = 0.0  # a support that shrinks …
    phi[2100:, 3, 11] = 0.7  # … and one that grows after the first samples of a chunk
    sizes = [1, 333, 1000, 7, 1159]
    p = phi.shape[2]
    p0 = rng.uniform(1.0, 1e4, size=p)
    out = {}
    for fast in (True, False):
        out[fast] = replay_arrays(_chunks(phi, y, sizes), n_parameters=p, p0=p0, block=block,
                                  every_blocks=every, fast=fast, **kwargs)
    f, r = out[True], out[False]
    assert _rel(f.theta, r.theta, 1e-6) < 1e-10
    assert _rel(f.cov, r.cov, 1e-9 * np.max(np.abs(r.cov))) < 1e-9
    assert _rel(f.a, r.a, 1e-12 * np.max(np.abs(r.a))) < 1e-11
    names = tuple(f"p{i}" for i in range(p))
    tf, tr = f.trajectory(names), r.trajectory(names)
    np.testing.assert_array_equal(tf.t, tr.t)
    np.testing.assert_array_equal(tf.resets, tr.resets)
    # early rows are barely determined: compare against each row's own uncertainty
    assert np.max(np.abs(tf.theta - tr.theta) / tr.std) < 1e-8
    np.testing.assert_allclose(tf.std, tr.std, rtol=1e-8)


@pytest.mark.parametrize("block", [1, 7])
def test_replay_kernel_gives_the_same_numbers_with_any_number_of_threads(rng, monkeypatch,
                                                                         block):
    """The compiled replay sums batches of blocks on the worker threads, the recursion takes
    them in order: bit-identical with 1, 2 and 3 threads, also when a row's support grows
    in the middle of a chunk (the batches after it are summed again)."""
    pytest.importorskip("numba")
    phi, y = _stacked_like(rng, 2500)
    phi[2100:, 3, 11] = 0.7  # a support that grows after the first samples of a chunk
    sizes = [1, 333, 1000, 7, 1159]
    p = phi.shape[2]
    names = tuple(f"p{i}" for i in range(p))
    runs = []
    for threads in (1, 2, 3):
        monkeypatch.setenv("LOADID_NUM_THREADS", str(threads))
        st = replay_arrays(_chunks(phi, y, sizes), n_parameters=p, p0=1e3, block=block,
                           every_blocks=2, memory=0.5, fast=True)
        runs.append((st.theta, st.a, st.trajectory(names)))
    for theta, a, traj in runs[1:]:
        np.testing.assert_array_equal(theta, runs[0][0])
        np.testing.assert_array_equal(a, runs[0][1])
        np.testing.assert_array_equal(traj.theta, runs[0][2].theta)
        np.testing.assert_array_equal(traj.std, runs[0][2].std)


def _lead_diagonal_spd(rng, p, q):
    """An SPD matrix (upper triangle filled, lower garbage) and an order ``perm`` in which the
    first ``q`` parameters' block is diagonal and parameter ``perm[q]`` couples to them."""
    perm = rng.permutation(p).astype(np.int64)
    x = rng.normal(size=(4 * p, p)) * rng.uniform(0.1, 10.0, size=p)
    lead = perm[:q]
    for k, col in enumerate(lead):  # each leading column only in its own rows
        x[:, col] = 0.0
        x[4 * k : 4 * k + 4, col] = rng.uniform(0.5, 2.0, size=4)
    a = x.T @ x + np.diag(rng.uniform(0.1, 1.0, size=p))
    if q < p:
        assert a[lead[0], perm[q]] != 0.0 or a[perm[q], lead[0]] != 0.0 or q == 0
    full = a.copy()
    a[np.tril_indices(p, -1)] = np.nan  # only the upper triangle may be read
    return a, full, perm


def _schur_one(kern, a, b, perm, q):
    """θ and diag A⁻¹ of one system by ``_lanes_schur`` alone in lane 3 of 5 (the other lanes
    NaN), in the parameters' order; None when the kernel refuses it."""
    p, lanes = a.shape[0], 5
    ap, bp = np.full((p, p, lanes), np.nan), np.full((p, lanes), np.nan)
    src = np.empty(p * (p + 1) // 2 + p, dtype=np.uint64)
    dst = np.empty_like(src)
    kern._lane_offsets(perm, lanes, src, dst)
    kern._to_lane_at(a, b, src, dst, ap, bp, 3)
    th, var = np.full((p, lanes), np.nan), np.full((p, lanes), np.nan)
    if kern._lanes_schur(ap, bp, q, 3, 4, np.empty((4, p, p, lanes)),
                         np.empty((8, max(p, 4), lanes)), th, var):
        return None
    theta, diag = np.empty(p), np.empty(p)
    theta[perm], diag[perm] = th[:, 3], var[:, 3]
    return theta, diag


@pytest.mark.parametrize("p, q", [(22, 12), (22, 2), (7, 6), (9, 9)])
def test_schur_kernel_solves_like_numpy(rng, p, q):
    """θ = A⁻¹b and diag A⁻¹ by eliminating the diagonal block first, against LAPACK."""
    from loadid_cli.estimators import _rls_kernels as kern

    a, full, perm = _lead_diagonal_spd(rng, p, q)
    b = rng.normal(size=p)
    assert kern._diagonal_lead(a, perm) == q
    theta, var = _schur_one(kern, a, b, perm, q)
    np.testing.assert_allclose(theta, np.linalg.solve(full, b), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(var, np.diag(np.linalg.inv(full)), rtol=1e-10)


def test_schur_kernel_refuses_what_is_not_positive_definite(rng):
    """A Schur complement that is not positive definite is refused (the replay then takes
    the general factorisation, and the numpy path after it)."""
    from loadid_cli.estimators import _rls_kernels as kern

    a, full, perm = _lead_diagonal_spd(rng, 8, 3)
    a[perm[5], perm[5]] = -1.0
    assert _schur_one(kern, a, rng.normal(size=8), perm, 3) is None
    a[perm[5], perm[5]] = full[perm[5], perm[5]]
    a[perm[1], perm[1]] = 0.0  # a diagonal entry of Δ
    assert _schur_one(kern, a, rng.normal(size=8), perm, 3) is None


@pytest.mark.parametrize("every", [1, 3])
def test_recurse_blocks_in_lanes_equals_one_system_at_a_time(rng, every):
    """``recurse_blocks`` solves its rows' systems 32 at a time in lanes (``_lanes_schur``):
    bit for bit one system at a time (``_lanes_schur`` on its lane alone, else
    ``_cholesky_solve``). From block 110 on, two offsets are coupled: the offsets' block is
    no longer diagonal, and the group of lanes with both kinds of system is solved one
    system at a time."""
    from loadid_cli.estimators import _rls_kernels as kern

    n_blk, n, r, q = 120, 10, 12, 10
    p = q + r
    phi, _ = _stacked_like(rng, n_blk * n, r=r, q=q)
    phi[110 * n, 0, q + 1] = 0.3  # a row with two offsets' columns
    y = rng.normal(size=(n_blk * n, r))
    rows = phi.reshape(n_blk, n * r, p)
    s_blk = np.einsum("kip,kiq->kpq", rows, rows)
    b_blk = np.einsum("kip,ki->kp", rows, y.reshape(n_blk, n * r))
    logw = np.full(n_blk, 10 * np.log(0.999))
    a0 = np.diag(rng.uniform(0.01, 0.1, size=p))
    b0 = a0 @ rng.normal(size=p)
    perm = np.r_[np.arange(q, p), np.arange(q)].astype(np.int64)  # offsets first
    n_rows = len(range(0, n_blk, every))
    got_th, got_var = np.empty((n_rows, p)), np.empty((n_rows, p))
    a, b = a0.copy(), b0.copy()
    assert n_rows > kern._LANES + 2  # full groups and a partial one
    assert kern.recurse_blocks(s_blk, b_blk, logw, 0, every, perm, a, b, a0, b0, got_th,
                               got_var) == n_rows
    ref_a, ref_b = a0.copy(), b0.copy()
    th, var = np.empty(p), np.empty(p)
    u, xi, d, w = np.empty((p, p)), np.empty((p, p)), np.empty(p), np.empty(p)
    leads = []
    for blk in range(n_blk):
        kern._accumulate_block(s_blk[blk], b_blk[blk], logw[blk], ref_a, ref_b, a0, b0)
        if blk % every:
            continue
        lead = kern._diagonal_lead(ref_a, perm)
        leads.append(lead)
        want = _schur_one(kern, ref_a, ref_b, perm, lead) if lead >= 2 else None
        if want is None:
            assert not kern._cholesky_solve(ref_a, ref_b, perm, u, xi, d, w, th, var)
            want = th, var
        np.testing.assert_array_equal(got_th[len(leads) - 1], want[0])
        np.testing.assert_array_equal(got_var[len(leads) - 1], want[1])
    assert set(leads) == {r, 1}  # both factorisations were taken
    kern._fill_lower(ref_a)
    np.testing.assert_array_equal(a, ref_a)
    np.testing.assert_array_equal(b, ref_b)


def test_recurse_blocks_refuses_a_system_that_is_not_positive_definite(rng):
    """A row's information that is not positive definite ends the compiled run (−1): the
    caller then takes the numpy path."""
    from loadid_cli.estimators import _rls_kernels as kern

    phi, y = _stacked_like(rng, 50 * 10)
    p = phi.shape[2]
    rows = phi.reshape(50, 120, p)
    s_blk = np.einsum("kip,kiq->kpq", rows, rows)
    s_blk[40, 3, 3] = -1e9  # block 40 makes the information indefinite
    b_blk = np.einsum("kip,ki->kp", rows, y.reshape(50, 120))
    a0, b0 = np.eye(p), np.zeros(p)
    perm = np.r_[np.arange(10, p), np.arange(10)].astype(np.int64)
    out = np.empty((50, p)), np.empty((50, p))
    assert kern.recurse_blocks(s_blk, b_blk, np.zeros(50), 0, 1, perm, a0.copy(), b0.copy(),
                               a0, b0, *out) == -1


def _block_sums_by_einsum(phi, y, ell, n):
    """``S = Σ_j w_j Φ_jᵀΦ_j``, ``Σ_j w_j Φ_jᵀy_j`` and ``Σ_j ln λ_j`` of every block, by numpy
    (``w_j = exp(Σ_{i>j} ln λ_i)`` over the block)."""
    k = phi.shape[0] // n
    lb = ell.reshape(k, n)
    w = np.exp(np.cumsum(lb[:, ::-1], axis=1)[:, ::-1] - lb)  # Σ_{i>j} ℓ_i
    pb, yb = phi.reshape(k, n, *phi.shape[1:]), y.reshape(k, n, -1)
    s = np.einsum("kj,kjrp,kjrq->kpq", w, pb, pb)
    b = np.einsum("kj,kjrp,kjr->kp", w, pb, yb)
    return s, b, lb.sum(axis=1)


def _random_supports(rng, t, r, p, shared, private):
    """Rows on random supports: each row uses a random part of the ``shared`` first columns
    and, with probability ``private``, a column of its own after them."""
    phi = np.zeros((t, r, p))
    own = shared
    for i in range(r):
        use = rng.random(shared) < 0.7
        phi[:, i, :shared] = rng.normal(size=(t, shared)) * use
        if rng.random() < private and own < p:
            phi[:, i, own] = rng.uniform(0.5, 2.0) * (1.0 + 0.1 * rng.normal(size=t))
            own += 1
    return phi, rng.normal(size=(t, r))


@pytest.mark.parametrize("case", ["stacked", "net", "no-private", "odd", "sparse", "random",
                                  "diagonal", "empty-row"])
@pytest.mark.parametrize("forget", [False, True])
def test_block_sums_equal_the_weighted_gram_matrices(rng, case, forget):
    """``block_sums`` on its two ways (the shared columns' Gram matrix over all the block's
    rows, or every row's own support), against numpy's ``einsum`` of the definition."""
    from loadid_cli.estimators import _rls_kernels as kern

    t, n = 400, 10
    if case == "stacked":
        phi, y = _stacked_like(rng, t)
    elif case == "net":
        phi, y = _stacked_like(rng, t, r=6)
    elif case == "no-private":  # every column in several rows: shared only
        phi, y = rng.normal(size=(t, 6, 9)), rng.normal(size=(t, 6))
    elif case == "odd":  # an odd number of shared columns, a row without a column of its own
        phi, y = _stacked_like(rng, t, r=5, q=7)
        phi[:, 4, 7 + 4] = 0.0
    elif case == "sparse":  # block-diagonal rows: every row's own support is far cheaper
        phi = np.zeros((t, 4, 16))
        for i in range(4):
            phi[:, i, 4 * i : 4 * i + 4] = rng.normal(size=(t, 4))
        y = rng.normal(size=(t, 4))
    elif case == "diagonal":  # every row its own column alone: nothing shared
        phi = np.zeros((t, 4, 4))
        for i in range(4):
            phi[:, i, i] = rng.normal(size=t)
        y = rng.normal(size=(t, 4))
    elif case == "empty-row":  # a row that is zero in every sample
        phi, y = rng.normal(size=(t, 3, 5)), rng.normal(size=(t, 3))
        phi[:, 1] = 0.0
    else:
        phi, y = _random_supports(rng, t, 8, 16, 9, 0.6)
    r, p = phi.shape[1:]
    ell = -rng.uniform(0.0, 1e-2, size=t) if forget else np.zeros(t)
    cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
    kern.supports(phi, cols, counts)
    want_s, want_b, want_w = _block_sums_by_einsum(phi, y, ell, n)
    iu = np.triu_indices(p)
    for fn in (kern.block_sums, kern._block_sums_rows):
        k = t // n
        got_s, got_b, got_w = np.full((k, p, p), np.nan), np.empty((k, p)), np.empty(k)
        assert fn(phi, y, ell, n, cols, counts, got_s, got_b, got_w) == 0
        np.testing.assert_allclose(got_s[:, iu[0], iu[1]], want_s[:, iu[0], iu[1]],
                                   rtol=1e-12, atol=1e-13 * np.abs(want_s).max())
        np.testing.assert_allclose(got_b, want_b, rtol=1e-12, atol=1e-13 * np.abs(want_b).max())
        np.testing.assert_allclose(got_w, want_w, rtol=1e-14)


def test_block_sums_shared_layout():
    """The shared columns and each row's own: a column that one row alone uses is that row's;
    the mask has every bit set where a row's entry must be zero."""
    from loadid_cli.estimators import _rls_kernels as kern

    phi = np.zeros((1, 3, 6))
    phi[0, 0, [0, 1, 3]] = 1.0  # column 3: row 0's own
    phi[0, 1, [0, 1, 4, 5]] = 1.0  # columns 4 and 5 are row 1's alone: the first is private
    phi[0, 2, [1]] = 1.0  # no column of its own
    cols, counts = np.empty((3, 6), dtype=np.int64), np.empty(3, dtype=np.int64)
    kern.supports(phi, cols, counts)
    sh, pc = np.empty(6, dtype=np.int64), np.empty(3, dtype=np.int64)
    zbits = np.empty((3, 6), dtype=np.uint64)
    ms = kern._shared_layout(cols, counts, 6, sh, pc, zbits)
    assert sh[:ms].tolist() == [0, 1, 5]
    assert pc.tolist() == [3, 4, -1]
    assert ((zbits != 0) == (phi[0] == 0.0)).all()


@pytest.mark.parametrize("value, outside", [(1e-300, True), (np.nan, True), (-np.inf, True),
                                            (-0.0, False)])
@pytest.mark.parametrize("case", ["stacked", "sparse"])
def test_block_sums_find_an_entry_outside_the_supports(rng, value, outside, case):
    """A later sample with a nonzero (or NaN) entry where the supports say zero: −2, on both
    ways; a negative zero is a zero."""
    from loadid_cli.estimators import _rls_kernels as kern

    if case == "stacked":
        phi, y = _stacked_like(rng, 200)
    else:
        phi = np.zeros((200, 4, 16))
        for i in range(4):
            phi[:, i, 4 * i : 4 * i + 4] = rng.normal(size=(200, 4))
        y = rng.normal(size=(200, 4))
    r, p = phi.shape[1:]
    cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
    kern.supports(phi, cols, counts)
    phi[157, 2, int(cols[2, counts[2]])] = value  # a column outside row 2's support
    out = np.empty((20, p, p)), np.empty((20, p)), np.empty(20)
    for fn in (kern.block_sums, kern._block_sums_rows):
        code = fn(phi, y, np.zeros(200), 10, cols, counts, *out)
        assert code == (-2 if outside else 0)


@pytest.mark.parametrize("kind, offsets", [("stacked", True), ("net", True),
                                            ("single", False)])
def test_block_sums_from_the_basis_moments_equal_those_of_the_rows(rng, kind, offsets):
    """``_BasisSums``: the block sums from the moments of the basis functions (the replay of
    a problem) against the Gram matrices of the rows themselves (``block_sums``)."""
    from loadid_cli.estimators import _rls_kernels as kern
    from loadid_cli.estimators.recursive import _BasisSums

    rec, _, _ = thesis_sim(0.6, rng=np.random.default_rng(3))
    prob = make_problem(rec, model=kind, offsets=offsets)
    model = prob.model
    u = np.ascontiguousarray(model.basis_functions(prob.kinematics))[:600]
    r, p, n = model.n_outputs, model.n_parameters, 10
    sigma = rng.uniform(0.05, 2.0, size=r)
    phi = model.rows_from_basis(u, sigma)
    np.testing.assert_allclose(phi, model.regressor_rows(prob.kinematics, slice(0, 600), sigma))
    y = rng.normal(size=(600, r))
    coef, scale = model.regressor_coefficients(sigma)
    basis = _BasisSums(coef, scale, model.offsets, None)
    for ell in (np.zeros(600), -rng.uniform(0.0, 1e-2, size=600)):
        k = 600 // n
        cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
        kern.supports(phi, cols, counts)
        # NaN where block_sums writes nothing (the lower triangle): read nowhere below
        want_s, want_b, want_w = np.full((k, p, p), np.nan), np.empty((k, p)), np.empty(k)
        assert kern.block_sums(phi, y, ell, n, cols, counts, want_s, want_b, want_w) == 0
        stats, got_w = np.empty((k, basis.n_stats)), np.empty(k)
        kern.block_stats(u, y, ell, n, stats, got_w)
        got_s, got_b = np.full((k, p, p), np.nan), np.empty((k, p))
        basis.fill(stats, got_s, got_b)
        iu = np.triu_indices(p)
        upper = want_s[:, iu[0], iu[1]]
        np.testing.assert_allclose(got_s[:, iu[0], iu[1]], upper,
                                   rtol=1e-11, atol=1e-11 * np.abs(upper).max())
        np.testing.assert_allclose(got_b, want_b, rtol=1e-11, atol=1e-11 * np.abs(want_b).max())
        np.testing.assert_allclose(got_w, want_w, rtol=1e-14)


def test_replay_from_the_basis_takes_the_numpy_path_when_a_solve_fails(monkeypatch):
    """A compiled solve that fails hands the run to the numpy path, which forms the rows from
    the basis functions: the estimate is the reference's."""
    from loadid_cli.estimators import recursive

    rec, _, _ = thesis_sim(2.0, rng=np.random.default_rng(8))
    prob = make_problem(rec, model="stacked", offsets=True)
    ref = RecursiveLeastSquares(chunk_size=700, fast=False).replay(prob)
    kern = recursive._kernels()
    monkeypatch.setattr(kern, "recurse_blocks", lambda *args: -1)
    got = RecursiveLeastSquares(chunk_size=700, fast=True).replay(prob)
    np.testing.assert_allclose(got.estimate.theta, ref.estimate.theta, rtol=1e-10)
    # the first rows (one sample and the prior) are barely determined: their solves amplify
    # the rounding of the rows' products (fresh arrays against views of a chunk) to ~1e-6 σ
    tg, tr = got.trajectory, ref.trajectory
    assert np.max(np.abs(tg.theta[2:] - tr.theta[2:]) / tr.std[2:]) < 1e-8
    np.testing.assert_allclose(tg.std[2:], tr.std[2:], rtol=1e-8)


def test_estimator_fast_and_reference_give_the_same_estimate():
    rec, _, _ = thesis_sim(4.0, rng=np.random.default_rng(7))
    prob = make_problem(rec, model="stacked", offsets=True)
    fast = RecursiveLeastSquares(memory=2.0, chunk_size=1500, fast=True).replay(prob)
    ref = RecursiveLeastSquares(memory=2.0, chunk_size=1500, fast=False).replay(prob)
    np.testing.assert_array_equal(fast.estimate.observable, ref.estimate.observable)
    obs = ref.estimate.observable
    np.testing.assert_allclose(fast.estimate.theta[obs], ref.estimate.theta[obs], rtol=1e-9)
    np.testing.assert_allclose(fast.estimate.std[obs], ref.estimate.std[obs], rtol=1e-8)
    assert len(fast.trajectory) == len(ref.trajectory)


_SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 3.0, 0.5, 1e-5, 1e-4, 9.9999999995e-5, 0.1, 2.5e-7,
                     99999.99999, 123456789.0, 1234567890.0, 9999999999.5, 1e9, 1e10, 1e16,
                     1e22, 1e-300, 5e-324, 1.00000000005, 1.00000000015, 999999999.95,
                     np.nan, np.inf, -np.inf])


def _trajectory(t, theta, std, resets):
    names = tuple(f"p{i}" for i in range(theta.shape[1]))
    return Trajectory(names, t, theta, std, resets)


def test_trajectory_csv_kernel_writes_pythons_text(rng):
    """The compiled writer gives the bytes of ``%.6f`` and ``%.10g``, edge cases included."""
    k, p = 5000, 4
    theta = rng.normal(size=(k, p)) * 10.0 ** rng.integers(-40, 40, size=(k, p))
    theta[100:300] = np.round(theta[100:300], 3)  # short decimals, ties at the last digit
    std = np.abs(rng.standard_cauchy(size=(k, p)))
    theta.flat[: _SPECIAL.size] = _SPECIAL
    std.flat[-_SPECIAL.size :] = -_SPECIAL
    t = np.cumsum(rng.uniform(0.0, 0.02, size=k)) - 5.0
    t[:6] = [-0.0, -1e-9, 5e-7, 1.5e-6, 1e7, 2.0000005]
    tr = _trajectory(t, theta, std, rng.integers(0, 12, size=k))
    assert tr.to_csv(fast=True) == tr.to_csv(fast=False)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (7, 3), elements=st.floats(allow_nan=True, allow_infinity=True)),
       arrays(np.float64, 7, elements=st.floats(-1e7, 1e7)))
def test_trajectory_csv_kernel_on_any_float(values, t):
    tr = _trajectory(t, values, np.abs(values[:, ::-1]), np.arange(7))
    assert tr.to_csv(fast=True) == tr.to_csv(fast=False)


def test_trajectory_csv_kernel_without_deviations_and_empty():
    """The gradient estimator's trajectory has no deviations (NaN); an empty one has no rows."""
    t = np.arange(4) * 0.01
    theta = np.array([[1.0, -2.5], [np.nan, 3.0], [np.inf, -np.inf], [-np.nan, 0.0]])
    tr = _trajectory(t, theta, np.full((4, 2), np.nan), np.zeros(4, dtype=int))
    assert tr.to_csv(fast=True) == tr.to_csv(fast=False)
    empty = _trajectory(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=int))
    assert empty.to_csv(fast=True) == empty.to_csv(fast=False) == "t,p0,p1,p0_std,p1_std,resets\n"


def test_online_state_written_from_outside_is_taken_up(rng):
    """Replacing ``R`` and ``z`` (as a caller restoring a saved state would) drops the
    permuted copy of the compiled path: the next update starts from the new state."""
    phi, y = _stacked_like(rng, 60)
    p = phi.shape[2]
    fast = OnlineRLS(p, p0=10.0, fast=True)
    ref = OnlineRLS(p, p0=10.0, fast=False)
    for k in range(30):
        fast.update(phi[k], y[k])
        ref.update(phi[k + 30], y[k + 30])
    fast._r, fast._z = ref._r.copy(), ref._z.copy()
    for k in range(30, 40):
        out_f = fast.update(phi[k], y[k])
        out_r = ref.update(phi[k], y[k])
    assert _rel(out_f, out_r, 1e-6) < 1e-10


def test_trajectory_csv_parts_are_its_text(rng):
    """The pieces a binary file is written from are the text, on both paths."""
    k, p = 9000, 3
    tr = _trajectory(np.arange(k) * 0.01, rng.normal(size=(k, p)),
                     np.abs(rng.normal(size=(k, p))), rng.integers(0, 3, size=k))
    for fast in (True, False):
        parts = tr.csv_parts(fast=fast)
        assert b"".join(parts).decode("utf-8") == tr.to_csv(fast=fast) == tr.to_csv(fast=False)
    assert len(tr.csv_parts(fast=True)) > 2  # the header, then the kernel's pieces


_PRELOAD = """
import sys, threading
import loadid_cli.estimators.recursive as rec
assert "numba" not in sys.modules
thread = rec.preload_kernels()
assert thread is not None and rec.preload_kernels() is not None
thread.join()
assert "numba" in sys.modules and "loadid_cli.estimators._rls_kernels" in sys.modules
# the head start does not decide the path of a short replay: that waits for _kernels()
assert rec._KERNELS is None and rec._use_fast(None, 10, rec._FAST_MIN_SAMPLES) is False
assert rec._kernels() is not None and rec.preload_kernels() is None
print("ok")
"""


def test_preload_loads_numba_but_decides_nothing():
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "LOADID_NUM_THREADS"}
    env["LOADID_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", _PRELOAD], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    env["LOADID_NUM_THREADS"] = "1"
    one = subprocess.run([sys.executable, "-c", "import loadid_cli.estimators.recursive as r; "
                          "print(r.preload_kernels())"], capture_output=True, text=True,
                         env=env, timeout=120)
    assert one.stdout.strip() == "None", one.stderr
