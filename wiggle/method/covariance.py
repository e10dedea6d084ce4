"""Sliding-window covariance of the perturbation (paper eq. 2), batch and streaming.

Both paths use one scheme, so they agree to rounding: the sample index axis is cut into
blocks of ``L`` samples (``L`` the window length). A window of ``L`` samples ending at
index ``i = b L + j`` is the tail ``j+1 .. L-1`` of block ``b-1`` plus the head ``0 .. j``
of block ``b``. Within each block the samples are centred on the block's first sample,
and head and tail sums of the first and second moments are running sums over at most
``L`` samples. Hence:

- no prefix sum ever runs over the whole session, so rounding does not grow with its
  length, and centring keeps a device held far off centre with small wiggles accurate
  (the cancellation of a plain cumulative-sum covariance is avoided);
- the batch path is a handful of vectorised passes (cumsum along the block axis);
- the streaming path is O(1) per sample: it adds the new sample to the head sums and,
  once per block, computes the block's tail sums (O(L) every L samples).

Covariances are the population form (divide by ``L``) with the window mean removed,
returned as the six unique components in the order (xx, yy, zz, xy, xz, yz).
"""

from __future__ import annotations

import numpy as np

#: Index pairs (row, column) of the six unique components, in storage order.
COMPONENTS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_I = np.array([c[0] for c in COMPONENTS])
_ZERO9 = (0.0,) * 9
_J = np.array([c[1] for c in COMPONENTS])


def to_matrices(c6: np.ndarray) -> np.ndarray:
    """Expand (..., 6) unique components (xx, yy, zz, xy, xz, yz) into (..., 3, 3) matrices."""
    out = np.empty((*c6.shape[:-1], 3, 3), dtype=c6.dtype)
    out[..., _I, _J] = c6
    out[..., _J, _I] = c6
    return out


def to_components(m: np.ndarray) -> np.ndarray:
    """The (..., 6) unique components (xx, yy, zz, xy, xz, yz) of (..., 3, 3) symmetric matrices."""
    return m[..., _I, _J]


def _moments(q: np.ndarray) -> np.ndarray:
    """Stack first moments and second-moment components: (..., 3) -> (..., 9)."""
    return np.concatenate([q, q[..., _I] * q[..., _J]], axis=-1)


#: Samples per internal group of blocks: keeps the working arrays in cache.
GROUP_SAMPLES = 1 << 13


def windowed_covariance(p: np.ndarray, window: int) -> np.ndarray:
    """Sliding-window covariance of perturbations (paper eq. 2), all samples at once.

    Parameters
    ----------
    p : (N, 3) perturbations, metres, one row per sample.
    window : L, the number of samples in a window (the current one included), >= 1.

    Returns
    -------
    (N, 6) covariance components (xx, yy, zz, xy, xz, yz) in m^2. Row ``i`` covers samples
    ``i-L+1 .. i``; rows ``i < L-1`` (incomplete window, warm-up) are NaN.

    Notes
    -----
    Population covariance, ``Sigma_i = (1/L) sum (p_k - mu_i)(p_k - mu_i)^T`` over the window.
    The block scheme in the module docstring keeps it accurate for offsets far larger than
    the wiggle and for sessions of any length. Indices are global: computing a chunk that
    starts at a multiple of ``L`` with the ``L`` samples before it prepended gives the same
    rows as the whole array. Internally the blocks are processed in cache-sized groups by
    :class:`BlockCovariance`, with the same operations in the same order as
    :class:`StreamingCovariance`.
    """
    p = np.asarray(p, dtype=np.float64)
    n = p.shape[0]
    L = window
    if n < L:
        return np.full((n, 6), np.nan)
    out = np.empty((n, 6))  # every row is written below: no fill pass over the whole array
    out[: L - 1] = np.nan
    out[L - 1] = first_window_covariance(p[:L])
    step = max(1, GROUP_SAMPLES // L) * L
    groups = BlockCovariance(L, min(step, n))
    rows = np.empty((6, min(step, n)))
    for lo in range(L, n, step):
        hi = min(lo + step, n)
        groups(p[lo - L : hi], rows[:, : hi - lo])
        out[lo:hi] = rows[:, : hi - lo].T
    return out


class BlockCovariance:
    """Covariances of the windows ending in a group of blocks, component-major (the batch path).

    Holds its scratch arrays, so that calls allocate nothing: a fresh array of this size is
    a fresh mapping from the kernel, and its page faults would cost more than the
    arithmetic. One instance per thread.

    Parameters
    ----------
    window : L, the number of samples in a window.
    max_rows : the most windows one call computes (``M - L`` below).

    Notes
    -----
    The head sums are running sums along each block (``np.cumsum``: sequential additions,
    the same as :class:`StreamingCovariance` makes). Summing across blocks in lock-step, one
    vectorised add per sample index, is about 5% faster on one thread but slower on two:
    its hundred short numpy calls per piece make the threads queue for the GIL.
    """

    def __init__(self, window: int, max_rows: int) -> None:
        L = window
        nb = -(-max_rows // L) + 1  # blocks of the longest segment
        self.window = L
        self.max_rows = max_rows
        self._x = np.empty(3 * nb * L)
        self._mom = np.empty(9 * nb * L)
        self._tail = np.empty((9, nb - 1, L))
        self._d = np.empty((3, nb - 1, L))
        self._u = np.empty((3, nb - 1, L))
        self._mean = np.empty((3, nb - 1, L))
        self._t = np.empty((3, nb - 1, L))
        self._cov = np.empty((6, nb - 1, L))
        self._n_tail = np.arange(L - 1, -1, -1, dtype=np.float64)  # samples in the tail, by j

    def __call__(self, seg: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Covariances of the windows that end after the first block of ``seg``.

        Parameters
        ----------
        seg : (M, 3) perturbations in m, ``L < M <= L + max_rows``, starting at a block
            boundary (a multiple of L in the session's sample index), so its first L samples
            are one whole block.
        out : (6, M - L) array to write: ``out[:, r]`` is the window ending at ``seg[L + r]``,
            components (xx, yy, zz, xy, xz, yz) in m^2.

        Returns
        -------
        ``out``
        """
        L = self.window
        m = seg.shape[0]
        if not L < m <= L + self.max_rows:
            raise ValueError(f"segment of {m} samples for window {L}, at most {self.max_rows} rows")
        nb = -(-m // L)
        heads, ref = self._heads(seg, nb)
        tail = _tails(heads[:, :-1], out=self._tail[:, : nb - 1])
        d = self._d[:, : nb - 1]
        np.subtract(ref[:, :-1, None], ref[:, 1:, None], out=d)  # r_{b-1} - r_b, along j
        whole = (nb - 1) * L == m - L
        cov = out.reshape(6, nb - 1, L) if whole else self._cov[:, : nb - 1]
        _combine_soa(
            heads[:, 1:],
            tail,
            self._n_tail,
            d,
            L,
            cov,
            (self._u[:, : nb - 1], self._mean[:, : nb - 1], self._t[:, : nb - 1]),
        )
        if not whole:
            out[:] = cov.reshape(6, -1)[:, : m - L]
        return out

    def _heads(self, seg: np.ndarray, nb: int) -> tuple[np.ndarray, np.ndarray]:
        """(9, nb, L) head sums and (3, nb) block references, block-major."""
        L, m = self.window, seg.shape[0]
        x = self._x[: 3 * nb * L].reshape(3, nb * L)
        x[:, :m] = seg.T
        x[:, m:] = seg[-1][:, None]  # pad the last block with its last sample
        x = x.reshape(3, nb, L)
        ref = x[:, :, 0].copy()  # r_b, each block's first sample
        mom = self._mom[: 9 * nb * L].reshape(9, nb, L)
        np.subtract(x, ref[:, :, None], out=mom[:3])  # q, centred per block
        for k, (i, j) in enumerate(COMPONENTS):
            np.multiply(mom[i], mom[j], out=mom[3 + k])
        return np.cumsum(mom, axis=2, out=mom), ref


def first_window_covariance(p0: np.ndarray) -> np.ndarray:
    """(6,) covariance of the first complete window (block 0, no tail), samples ``p0`` (L, 3) in m.

    By the same operations as the rest, so it matches :class:`StreamingCovariance`.
    """
    q = (p0 - p0[0]).T[:, None, :]
    mom = np.concatenate([q, q[_I] * q[_J]], axis=0)
    head = np.cumsum(mom, axis=2)[:, :, -1:]
    zero = np.zeros_like(head)
    cov = np.empty((6, 1, 1))
    scratch = (np.empty((3, 1, 1)), np.empty((3, 1, 1)), np.empty((3, 1, 1)))
    _combine_soa(head, zero, np.zeros(1), np.zeros((3, 1, 1)), p0.shape[0], cov, scratch)
    return cov.reshape(6)


def _tails(heads: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Tail sums ``tail[..., j] = sum_{k > j} mom[..., k]`` of blocks from their head sums.

    ``total - head[j]``: one subtraction instead of a second, reversed running sum. Both are
    sums over the same block, centred on its first sample, so the difference loses nothing
    that matters against the window's own sums. Into ``out`` (same shape) when given.
    """
    tail = np.subtract(heads[..., -1:], heads, out=out)
    tail[..., -1] = 0.0  # exactly: the last sample's tail is empty
    return tail


def _combine_soa(
    head: np.ndarray,
    tail: np.ndarray,
    n_tail: np.ndarray,
    d: np.ndarray,
    window: int,
    cov: np.ndarray,
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """Window covariances from head sums (reference r_b) and tail sums (reference r_{b-1}).

    Parameters
    ----------
    head, tail : (9, B, M) first-moment sums (3) then second-moment sums (6, xx yy zz xy xz yz).
    n_tail : (M,) samples in each tail.
    d : (3, B, M) or (3, B, 1) ``r_{b-1} - r_b``, which moves the tail sums onto the head's
        reference:
        ``sum (q + d)(q + d)^T = sum q q^T + t1 d^T + d u^T`` with ``t1 = sum q`` and
        ``u = t1 + n d``.
    window : L.
    cov : (6, B, M) array to write the covariance components into.
    scratch : three arrays of shape (3, B, M), overwritten.

    Returns
    -------
    ``cov``
    """
    u, mean, t = scratch
    t1 = tail[:3]
    # The tail's first moments on the head's reference, u = t1 + n d; then
    # (d t1^T + t1 d^T + n d d^T)_ij = t1_i d_j + d_i u_j.
    np.multiply(n_tail, d, out=u)
    u += t1
    np.add(head[:3], u, out=mean)
    mean /= window
    # Per component the same operations, in the same order, as StreamingCovariance; done on
    # groups of components at once, because with two threads every numpy call is a chance
    # to queue for the GIL.
    np.add(head[3:], tail[3:], out=cov)
    for c, i, j in _GROUPS:
        tc = t[: c.stop - c.start]
        np.multiply(t1[i], d[j], out=tc)
        cov[c] += tc
        np.multiply(d[i], u[j], out=tc)
        cov[c] += tc
    cov /= window
    for c, i, j in _GROUPS:
        tc = t[: c.stop - c.start]
        np.multiply(mean[i], mean[j], out=tc)
        cov[c] -= tc
    return cov


#: COMPONENTS in groups of slices (components, rows i, rows j): (xx, yy, zz) = (i, i) for
#: i = 0..2; (xy, xz) = (0, j) for j = 1..2; (yz) = (1, 2).
_GROUPS = (
    (slice(0, 3), slice(0, 3), slice(0, 3)),
    (slice(3, 5), slice(0, 1), slice(1, 3)),
    (slice(5, 6), slice(1, 2), slice(2, 3)),
)


class StreamingCovariance:
    """Sliding-window covariance updated one sample at a time, O(1) amortised per sample.

    Uses the same block scheme as :func:`windowed_covariance`, so after ``push``-ing the
    samples of an array one by one, the returned rows equal the batch rows to rounding.

    Parameters
    ----------
    window : L, the number of samples in a window.
    """

    def __init__(self, window: int) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window = window
        self.count = 0
        # Plain Python floats: for one sample at a time they cost far less than numpy's
        # per-call overhead, and the arithmetic mirrors windowed_covariance operation for
        # operation, so both paths round the same way.
        self._block = np.empty((window, 3))  # the block being filled, raw samples
        self._ref = (0.0, 0.0, 0.0)  # r_b of the block being filled
        self._prev_ref = (0.0, 0.0, 0.0)
        self._head = [0.0] * 9
        self._prev_tail: list[list[float]] = [[0.0] * 9 for _ in range(window)]
        self._delta = (0.0, 0.0, 0.0)

    @property
    def full(self) -> bool:
        """True once the window holds L samples."""
        return self.count >= self.window

    def push(self, sample: np.ndarray) -> np.ndarray | None:
        """Add one perturbation sample (3,) in metres.

        Returns
        -------
        (6,) covariance components (xx, yy, zz, xy, xz, yz) in m^2 of the window ending at
        this sample, or None while the window is not yet full (warm-up).
        """
        c = self.push_values(float(sample[0]), float(sample[1]), float(sample[2]))
        return None if c is None else np.array(c)

    def push_values(self, x0: float, x1: float, x2: float) -> tuple[float, ...] | None:
        """:meth:`push` on three floats, returning the six components as a tuple (or None)."""
        L = self.window
        j = self.count % L
        if j == 0:
            if self.count:
                self._close_block()
            self._delta = (self._prev_ref[0] - x0, self._prev_ref[1] - x1, self._prev_ref[2] - x2)
            self._ref = (x0, x1, x2)
            self._head = [0.0] * 9
        self._block[j] = (x0, x1, x2)
        r = self._ref
        q0, q1, q2 = x0 - r[0], x1 - r[1], x2 - r[2]
        h = self._head
        h[0] += q0
        h[1] += q1
        h[2] += q2
        h[3] += q0 * q0
        h[4] += q1 * q1
        h[5] += q2 * q2
        h[6] += q0 * q1
        h[7] += q0 * q2
        h[8] += q1 * q2
        self.count += 1
        if self.count < L:
            return None
        if self.count == L:  # the first complete window is block 0 itself
            tail, n, d = _ZERO9, 0.0, (0.0, 0.0, 0.0)
        else:
            tail, n, d = self._prev_tail[j], L - 1.0 - j, self._delta
        # The same operations, in the same order, as _combine_soa.
        t0, t1, t2 = tail[0], tail[1], tail[2]
        u0, u1, u2 = n * d[0] + t0, n * d[1] + t1, n * d[2] + t2
        m0, m1, m2 = (h[0] + u0) / L, (h[1] + u1) / L, (h[2] + u2) / L
        xx = h[3] + tail[3] + t0 * d[0] + d[0] * u0
        yy = h[4] + tail[4] + t1 * d[1] + d[1] * u1
        zz = h[5] + tail[5] + t2 * d[2] + d[2] * u2
        xy = h[6] + tail[6] + t0 * d[1] + d[0] * u1
        xz = h[7] + tail[7] + t0 * d[2] + d[0] * u2
        yz = h[8] + tail[8] + t1 * d[2] + d[1] * u2
        return (
            xx / L - m0 * m0,
            yy / L - m1 * m1,
            zz / L - m2 * m2,
            xy / L - m0 * m1,
            xz / L - m0 * m2,
            yz / L - m1 * m2,
        )

    def _close_block(self) -> None:
        """Precompute the tail sums of the block just filled (O(L), once per L samples)."""
        mom = _moments(self._block - np.asarray(self._ref))
        self._prev_tail = _tails(np.cumsum(mom, axis=0).T).T.tolist()
        self._prev_ref = self._ref

    def __repr__(self) -> str:
        return f"StreamingCovariance(window={self.window}, count={self.count})"
