"""Quaternions, vectorised: from rotation matrices, sign continuity, slerp along time.

Quaternions are (x, y, z, w), scipy's order. Matrices are rotation matrices (orthonormal,
det +1), row-major. ``q`` and ``-q`` are the same rotation; a *sign-continuous* sequence
picks, for each sample, the sign nearest the previous one, so that interpolation and a
controller's filter take the short way.
"""

from __future__ import annotations

import numpy as np


def quaternion_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w), w >= 0, of (N, 3, 3) rotation matrices.

    Shepperd's method: of the four candidates ``4 w^2 = 1 + trace`` and
    ``4 x^2 = 1 + 2 m00 - trace`` (and y, z alike), the largest is taken as the pivot, so the
    division is always by a number >= 1/2 and the result is accurate for every rotation
    (Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1(3), 1978).

    Parameters
    ----------
    m : (N, 3, 3) rotation matrices.

    Returns
    -------
    (N, 4) quaternions (x, y, z, w), normalised, w >= 0.
    """
    m = np.asarray(m, dtype=np.float64)
    n = m.shape[0]
    out = np.empty((n, 4))
    for lo in range(0, n, _CHUNK):
        out[lo : lo + _CHUNK] = _shepperd(m[lo : lo + _CHUNK])
    return out


_CHUNK = 1 << 15


def _shepperd(m: np.ndarray) -> np.ndarray:
    return shepperd_components(
        m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], m[:, 0, 1], m[:, 1, 0], m[:, 0, 2], m[:, 2, 0],
        m[:, 1, 2], m[:, 2, 1],
    ).T  # fmt: skip


#: Rows of the ``work`` buffer of :func:`shepperd_components`.
SHEPPERD_WORK_ROWS = 20


def shepperd_components(
    m00: np.ndarray,
    m11: np.ndarray,
    m22: np.ndarray,
    m01: np.ndarray,
    m10: np.ndarray,
    m02: np.ndarray,
    m20: np.ndarray,
    m12: np.ndarray,
    m21: np.ndarray,
    out: np.ndarray | None = None,
    work: np.ndarray | None = None,
) -> np.ndarray:
    """Shepperd's method on the entries of N rotation matrices, each an (N,) array (any
    strides: the batch kernel passes rows of its component-major buffer).

    Parameters
    ----------
    m00 ... m21 : (N,) the entries ``m_rc`` of the matrices.
    out : (4, N) array for the result, or None.
    work : (:data:`SHEPPERD_WORK_ROWS`, >= N) float64 scratch, C-contiguous, overwritten;
        or None. The batch kernel passes rows of its own buffer (no fresh memory).

    Returns
    -------
    (4, N) quaternions (x, y, z, w), w >= 0, component-major (``out`` when given).

    Notes
    -----
    The pivot is the first largest of the four candidates, as ``argmax`` picks it, found
    by three comparisons; each component is then gathered from the pivot's row of the
    table of candidates, sums and differences by one ``take`` on a flat index (masked
    copies and masked ufuncs cost ten times more). Every value goes through the same
    operations in the same order as in a gather from a stacked table, so the bits do not
    depend on how it is computed (``tests/test_orientation.py``).
    """
    n = m00.shape[0]
    q = np.empty((4, n)) if out is None else out
    buf = np.empty((SHEPPERD_WORK_ROWS, n)) if work is None else work
    if not buf.flags.c_contiguous or buf.shape[0] < SHEPPERD_WORK_ROWS or buf.shape[1] < n:
        raise ValueError(f"work: C-contiguous, at least ({SHEPPERD_WORK_ROWS}, {n})")
    width = buf.shape[1]
    w = buf[:, :n]
    # table[c, k]: component c of 4 q_k (x, y, z, w) for pivot k; the table is symmetric.
    table = w[0:16].reshape(4, 4, n)
    tr = w[16]
    pivot, index = w[17].view(np.int64), w[18].view(np.int64)
    wins = w[19].view(np.bool_)[:n]
    np.add(m00, m11, out=tr)
    tr += m22
    # The candidates 4 * (x^2, y^2, z^2, w^2) = 1 + 2 m_kk - trace (k = x, y, z), 1 + trace
    for k, mkk in enumerate((m00, m11, m22)):
        cand = table[k, k]
        np.multiply(mkk, 2.0, out=cand)
        cand += 1.0
        cand -= tr
    np.add(tr, 1.0, out=table[3, 3])
    # Sums and differences of the off-diagonal pairs: 4xy = m01 + m10, 4wx = m21 - m12, ...
    for (i, j), a, b, op in (
        ((0, 1), m01, m10, np.add),
        ((0, 2), m02, m20, np.add),
        ((1, 2), m12, m21, np.add),
        ((0, 3), m21, m12, np.subtract),
        ((1, 3), m02, m20, np.subtract),
        ((2, 3), m10, m01, np.subtract),
    ):
        op(a, b, out=table[i, j])
        np.copyto(table[j, i], table[i, j])
    top = tr  # the trace is spent: the running largest candidate
    np.copyto(top, table[0, 0])
    pivot[:] = 0
    for k in (1, 2, 3):
        # Strictly larger: a tie keeps the earlier pivot, as argmax does. A candidate that
        # wins is larger than all before it, so the pivot is the last one to win.
        np.greater(table[k, k], top, out=wins)
        np.maximum(top, table[k, k], out=top)
        np.multiply(wins, k, out=index)
        np.maximum(pivot, index, out=pivot)
    # Row k of table[c] is row 4c + k of the buffer: a flat index into its rows 4c..4c+3.
    np.multiply(pivot, width, out=index)
    index += np.arange(n)
    flat = buf.reshape(-1)
    for c in range(4):
        # In range by construction (pivot in 0..3), so no bounds checks ("clip").
        flat[4 * c * width : (4 * c + 4) * width].take(index, out=q[c], mode="clip")
    half = top
    np.sqrt(top, out=half)
    np.divide(0.5, half, out=half)  # 1 / (4 * the pivot component), the pivot >= 1/2
    q *= half
    norm, square, sign = table[0, 0], table[0, 1], table[0, 2]  # the table is spent
    np.multiply(q[0], q[0], out=norm)
    for c in (1, 2, 3):
        np.multiply(q[c], q[c], out=square)
        norm += square
    np.sqrt(norm, out=norm)
    q /= norm
    # w >= 0 (-q is the same rotation): times -1 where w < 0, times 1 elsewhere.
    np.less(q[3], 0.0, out=wins)
    np.multiply(wins, -2.0, out=sign)
    sign += 1.0
    q *= sign
    return q


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs so that consecutive quaternions (N, 4) have a non-negative dot product and
    the first has ``w ≥ 0``. The rotations are unchanged (q and −q are the same rotation)."""
    q = np.array(q, dtype=float)
    if len(q) == 0:
        return q
    step = np.ones(len(q))
    step[0] = -1.0 if q[0, 3] < 0 else 1.0
    step[1:] = np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0, -1.0, 1.0)
    return q * np.cumprod(step)[:, None]


def slerp(t_knots: np.ndarray, q_knots: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions along time, held at the ends.

    Between knots ``i`` and ``i + 1`` at ``u = (t - t_i) / (t_{i+1} - t_i)``:
    ``q = (sin((1 - u) θ) q_i + sin(u θ) q_{i+1}) / sin θ`` with ``cos θ = q_i · q_{i+1}``,
    the second knot's sign taken so that ``θ ≤ π/2`` (the short way); the constant angular
    velocity rotation from one knot to the next (Shoemake 1985).

    Parameters
    ----------
    t_knots : (M,) s, strictly increasing.
    q_knots : (M, 4) unit quaternions (x, y, z, w).
    t : (N,) s.

    Returns
    -------
    (N, 4) unit quaternions (x, y, z, w); a ``t`` on a knot gives that knot exactly.
    """
    t_knots = np.asarray(t_knots, dtype=float)
    q_knots = continuous_quaternions(q_knots)
    t = np.asarray(t, dtype=float)
    if len(t_knots) == 1:
        return np.repeat(q_knots, len(t), axis=0)
    i = np.clip(np.searchsorted(t_knots, t, side="right") - 1, 0, len(t_knots) - 2)
    u = np.clip((t - t_knots[i]) / (t_knots[i + 1] - t_knots[i]), 0.0, 1.0)
    a, b = q_knots[i], q_knots[i + 1]
    cos = np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-9  # the same rotation (or nearly): the linear blend is exact enough
    safe = np.where(small, 1.0, sin)
    wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    wb = np.where(small, u, np.sin(u * theta) / safe)
    q = wa[:, None] * a + wb[:, None] * b
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # Exact knots: u == 0 or 1 must return the stored quaternion bit for bit.
    q[u == 0.0] = a[u == 0.0]
    q[u == 1.0] = b[u == 1.0]
    return q
