"""Closed-form eigensolver for batches of real symmetric 3x3 matrices.

:func:`eigh3` replaces :func:`numpy.linalg.eigh` for stacks of symmetric 3x3 matrices given by
their six unique components. It uses no LAPACK and no compiled code of its own: every step is a
numpy ufunc applied to whole columns of a chunk of rows, so a matrix costs a few hundred
floating-point operations instead of a LAPACK call (for N = 1e6 about 0.1 s on one core, some
9-10 times less than ``numpy.linalg.eigh`` on the (N, 3, 3) stack).

Method
------
Write ``A = q I + B`` with ``q = tr(A) / 3``; ``B`` is traceless and has the eigenvectors of ``A``.

1. *Isolated eigenvalue.* With ``p = sqrt(tr(B^2) / 6)`` and ``r = det(B) / (2 p^3)`` the
   eigenvalues of ``B`` are ``2 p cos(theta/3 + 2 pi k / 3)`` with ``theta = acos(r)`` (Smith
   1961). Only the root farthest from the other two is taken from this formula: the largest one
   if ``r >= 0``, the smallest one otherwise. Its derivative with respect to ``r`` stays bounded
   as ``|r| -> 1``, so the rounding error of ``r`` costs it nothing even when the other two roots
   (nearly) coincide; those two have derivatives growing like ``1 / sqrt(1 - r^2)``, would lose
   half the digits (``sqrt(eps)``) and are therefore computed differently (step 3).
2. *Its eigenvector* spans the range of ``adj(B - lam I) = c v v^T``, where ``c`` is the product of
   the two gaps and therefore at least ``6 p^2``. A sign-aligned sum of the three columns of the
   adjugate (the columns are the row cross products of ``B - lam I`` used by Kopp 2008 and
   Eberly 2014) has a norm comparable to ``c`` whatever the direction of ``v``, so unlike
   choosing the largest cross product it needs no per-row pivot selection.
3. *The remaining pair* is obtained as in Eberly's robust solver: build an orthonormal basis
   ``(u, w)`` of the plane orthogonal to ``v`` (the branch-free construction of Duff et al. 2017),
   form the 2x2 block ``[u w]^T B [u w]`` and diagonalise it with a cancellation-free half-angle
   formula. This yields the two other eigenvalues to full accuracy and eigenvectors that are
   orthonormal by construction, however close the two eigenvalues are. For exactly repeated
   eigenvalues any orthonormal basis of the eigenspace is returned.

The columns of ``V`` are then arranged in ascending eigenvalue order with ``det(V) = +1``.

All of this is branch-free, so it vectorises over rows; the only data-dependent branch handles
rows whose deviatoric part is tiny, huge or exactly zero (``tr(B^2) / 2`` outside
``[1e-140, 1e140]``, e.g. multiples of the identity): those are rescaled by exact powers of two
so that no intermediate can overflow or underflow.

:func:`solve_components` works component-major (one contiguous array per matrix entry) in a
work buffer the caller allocates once, every operation a numpy ufunc writing in place; the
batch kernel (:mod:`wiggle.method.stiffness`) calls it on pieces of rows straight from the
covariance. :func:`eigh3`, the row-major interface, runs it on chunks of 8192 rows.

Accuracy (measured against LAPACK, errors relative to the largest absolute entry of each matrix):
eigenvalues within a few ``1e-15``, ``V diag(w) V^T`` reproduces ``A`` to a few ``1e-15`` and
``V^T V = I`` to about ``1e-15``, including repeated and nearly repeated eigenvalues, rank-1 and
rank-2 matrices, multiples of the identity and entries from ``1e-300`` to ``1e300``. Eigenvectors
of (nearly) repeated eigenvalues are as ill-conditioned as they are for LAPACK; spectral functions
``V diag(f(w)) V^T`` are not affected by that.

References
----------
.. [1] O. K. Smith, "Eigenvalues of a symmetric 3x3 matrix", Communications of the ACM 4(4), 168
   (1961).
.. [2] J. Kopp, "Efficient numerical diagonalization of hermitian 3x3 matrices", International
   Journal of Modern Physics C 19(3), 523-548 (2008), arXiv:physics/0610206.
.. [3] D. Eberly, "A Robust Eigensolver for 3x3 Symmetric Matrices", Geometric Tools (2014, rev.
   2021), https://www.geometrictools.com/Documentation/RobustEigenSymmetric3x3.pdf
.. [4] T. Duff, J. Burgess, P. Christensen, C. Hery, A. Kensler, M. Liani, R. Villemin,
   "Building an Orthonormal Basis, Revisited", Journal of Computer Graphics Techniques 6(1)
   (2017).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CHUNK", "N_WORK_ROWS", "eigh3", "solve_components"]

# Rows per chunk: small enough for the live part of the 48 work rows (64 KiB each) to stay in the
# L2 cache, large enough that the Python cost of the ~140 ufunc calls per chunk stays below ~10%.
CHUNK = 8192
N_WORK_ROWS = 48

# Rows with tr(B^2) / 2 outside this range are rescaled first; inside it no intermediate (up to
# fourth powers of the entries of B) can overflow or lose precision to underflow.
_H_LO = 1e-140
_H_HI = 1e140

# Pushed onto the diagonal difference of the 2x2 block, away from zero, so that an exactly
# degenerate block still yields a unit eigenvector (the canonical one if the block is diagonal);
# negligible against any block entry reachable in range.
_DD_NUDGE = np.array(1e-150)

# 0-d arrays are accepted by ufuncs with less call overhead than Python floats.
_HALF = np.array(0.5)
_ONE = np.array(1.0)
_TWO = np.array(2.0)
_FOUR = np.array(4.0)
_THIRD = np.array(1.0 / 3.0)
_SIXTH = np.array(1.0 / 6.0)


def _rescale_rows(
    c6: np.ndarray,
    sel: np.ndarray | slice,
    X: np.ndarray,
    S: np.ndarray,
    H: np.ndarray,
    q: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Overwrite the deviatoric data of rows ``sel`` by an exactly rescaled copy.

    The rows are scaled by a power of two so that the largest entry is below one, shifted, and the
    deviatoric part is scaled again by a power of two to have its largest entry in ``[0.5, 1)``.
    The chunk solver then works on well-scaled numbers; the returned exponents undo the scaling of
    the eigenvalues exactly. Exactly scalar rows (zero deviatoric part) are flagged because their
    eigenvalues are known exactly.
    """
    # Component-major like the solver, so that the reductions run over contiguous rows.
    r = np.ascontiguousarray(c6[:, sel])
    with np.errstate(over="ignore", invalid="ignore"):
        e1 = np.frexp(np.max(np.abs(r), axis=0))[1]
        r = np.ldexp(r, -e1)
        qs = (r[0] + r[1] + r[2]) / 3.0
        r[:2] -= qs
        r[2] = -(r[0] + r[1])
        e2 = np.frexp(np.max(np.abs(r), axis=0))[1]
        r = np.ldexp(r, -e2)
    sq = r * r
    h = 0.5 * (sq[0] + sq[1] + sq[2]) + sq[3] + sq[4] + sq[5]
    scalar = h == 0.0
    # Any positive value keeps the solver finite; the eigenvalues of these rows are replaced.
    h[scalar] = 1.0
    X[:, sel] = r
    S[:, sel] = sq
    H[sel] = h
    q[sel] = 0.0
    return e1, e2, qs, scalar


def solve_components(c6: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decompose ``n`` matrices given component-major, in a work buffer (the fast path).

    Parameters
    ----------
    c6 : (6, n) unique components ``(xx, yy, zz, xy, xz, yz)``, one row per component (any
        strides; a contiguous row per component is fastest). Not modified.
    work : (N_WORK_ROWS, >= n) float64 scratch buffer, C-contiguous; its first ``n`` columns
        are overwritten.

    Returns
    -------
    w : (3, n) eigenvalues in ascending order, a view of ``work``.
    v : (3, 3, n) eigenvectors, ``v[i, k]`` component ``i`` of the unit eigenvector of ``w[k]``
        (row-major matrices along the last axis, det +1), a view of ``work``.

    All intermediates are rows of ``work`` (component-major, contiguous along the batch) so that
    each ufunc call runs over contiguous memory; buffers are reused as soon as they are dead.
    """
    n = c6.shape[1]
    F = work[:, :n]

    # --- deviatoric part B = A - q I and H = tr(B^2) / 2 -------------------------------------
    X = F[0:6]  # b_xx, b_yy, b_zz, b_xy, b_xz, b_yz
    c0, c1, c2, c3, c4, c5 = X
    q = F[6]
    S = F[7:13]  # squares of the entries of B (only the off-diagonal ones are kept)
    s3, s4, s5 = S[3:]
    H = F[13]
    t = F[14]
    np.copyto(X, c6)
    # Huge rows may overflow here; they fail the range check below and are redone exactly.
    with np.errstate(over="ignore", invalid="ignore"):
        np.add(c0, c1, out=q)
        np.add(q, c2, out=q)
        np.multiply(q, _THIRD, out=q)
        np.subtract(X[:2], q, out=X[:2])
        # b_zz = -(b_xx + b_yy) makes tr(B) vanish to rounding of B itself rather than of q; all
        # formulas below assume tr(B) = 0 and an O(eps |q|) trace would dominate a tiny B.
        np.add(c0, c1, out=c2)
        np.negative(c2, out=c2)
        np.square(X[3:], out=S[3:])
        # With b_zz = -(b_xx + b_yy) the diagonal part of tr(B^2) / 2 is b_yy^2 - b_xx b_zz.
        np.square(c1, out=H)
        np.multiply(c0, c2, out=t)
        np.subtract(H, t, out=H)
        np.add(H, s3, out=H)
        np.add(H, s4, out=H)
        np.add(H, s5, out=H)
    rescaled = None
    lo, hi = H.min(), H.max()
    if not (lo >= _H_LO and hi <= _H_HI):  # also catches NaN
        idx = np.flatnonzero(~((H >= _H_LO) & (H <= _H_HI)))
        # A slice avoids fancy-index copies when the whole chunk needs it (e.g. all zeros).
        sel = idx if idx.size < n else slice(None)
        rescaled = (idx, sel, *_rescale_rows(c6, sel, X, S, H, q))

    # --- isolated eigenvalue lam (Smith's formula) -------------------------------------------
    p = F[15]
    np.multiply(H, _THIRD, out=t)
    np.sqrt(t, out=p)
    np.multiply(t, p, out=t)
    np.divide(_HALF, t, out=t)  # 1 / (2 p^3)
    det = F[16]
    c34 = F[17]
    t2 = F[18]
    np.multiply(c1, c2, out=det)
    np.subtract(det, s5, out=det)
    np.multiply(det, c0, out=det)
    np.multiply(c1, s4, out=t2)
    np.subtract(det, t2, out=det)
    np.multiply(c2, s3, out=t2)
    np.subtract(det, t2, out=det)
    np.multiply(c3, c4, out=c34)
    np.multiply(c34, c5, out=t2)
    np.multiply(t2, _TWO, out=t2)
    np.add(det, t2, out=det)
    # |r| is clipped because rounding can push it past 1, outside the domain of acos.
    np.abs(det, out=t2)
    np.multiply(t2, t, out=t)
    np.minimum(t, _ONE, out=t)
    np.arccos(t, out=t)
    # 2 cos(theta/3) = 4 / (1 + tan(theta/6)^2) - 2: numpy's float64 tan is vectorised, cos is not.
    np.multiply(t, _SIXTH, out=t)
    np.tan(t, out=t)
    np.square(t, out=t)
    np.add(t, _ONE, out=t)
    beta = F[19]  # |lam|
    np.divide(_FOUR, t, out=beta)
    np.subtract(beta, _TWO, out=beta)
    np.multiply(beta, p, out=beta)
    lam = F[20]
    np.copysign(beta, det, out=lam)
    sr = F[21]  # +1 if lam is the largest eigenvalue, -1 if it is the smallest
    np.copysign(_ONE, det, out=sr)
    fm = F[22]  # 1.0 where lam is the smallest eigenvalue: selects the column order below
    np.signbit(det, out=fm)

    # --- eigenvector of lam: sign-aligned sum of the columns of adj(B - lam I) ---------------
    Md = F[7:10]
    m0, m1, m2 = Md
    np.subtract(X[:3], lam, out=Md)
    a00, a11, a22, a01, a02, a12 = F[23:29]
    np.multiply(m1, m2, out=a00)
    np.subtract(a00, s5, out=a00)
    np.multiply(m0, m2, out=a11)
    np.subtract(a11, s4, out=a11)
    np.multiply(m0, m1, out=a22)
    np.subtract(a22, s3, out=a22)
    np.multiply(c4, c5, out=a01)
    np.multiply(c3, m2, out=t)
    np.subtract(a01, t, out=a01)
    np.multiply(c3, c5, out=a02)
    np.multiply(c4, m1, out=t)
    np.subtract(a02, t, out=a02)
    np.multiply(c5, m0, out=a12)
    np.subtract(c34, a12, out=a12)
    # Column j of c v v^T is c v_j v. Adding column 1 with the sign of a01 and then column 2 with
    # the sign of the partial sum's z component never cancels: a sign that rounding gets wrong
    # belongs to a term that is negligible anyway, so |sum| >= c max_j |v_j| * O(1).
    V3 = F[29:32]
    vx, vy, vz = V3
    sg = F[32]
    np.abs(a01, out=vx)
    np.add(vx, a00, out=vx)
    np.copysign(_ONE, a01, out=sg)
    np.multiply(sg, a11, out=vy)
    np.add(vy, a01, out=vy)
    np.multiply(sg, a12, out=vz)
    np.add(vz, a02, out=vz)
    np.copysign(_ONE, vz, out=sg)
    np.multiply(sg, a02, out=t)
    np.add(vx, t, out=vx)
    np.multiply(sg, a12, out=t)
    np.add(vy, t, out=vy)
    np.multiply(sg, a22, out=t)
    np.add(vz, t, out=vz)
    SQ = F[23:26]
    np.square(V3, out=SQ)
    np.add(SQ[0], SQ[1], out=t)
    np.add(t, SQ[2], out=t)
    np.sqrt(t, out=t)
    np.divide(_ONE, t, out=t)
    np.multiply(V3, t, out=V3)

    # --- basis of the complement and the 2x2 block ------------------------------------------
    # Duff et al.: with s = sign(vz) and k = 1/(s + vz), the vectors
    #   u = s xk v + (-1, 0, xk),  w = s yk v + (0, -1, yk),  xk = vx k, yk = vy k,
    # are orthonormal and orthogonal to v; det[u, w, v] = s. Because B v = lam v, the block
    # entries reduce to short expressions in xk, yk and the entries of B - lam I.
    s = F[32]
    sig = F[33]  # s + vz = s (1 + |vz|), never small
    k = F[34]
    XY = F[35:37]
    xk, yk = XY
    np.copysign(_ONE, vz, out=s)
    np.add(vz, s, out=sig)
    np.divide(_ONE, sig, out=k)
    np.multiply(V3[:2], k, out=XY)
    # The block is formed for sr * B, whose isolated eigenvalue is the largest, so that the pair
    # vector with the larger eigenvalue of sr * B is always the middle column of V. Its diagonal
    # difference dd = sr (m00 - m11) / 2 = sr m00 + |lam| / 2 uses m00 + m11 = tr(B) - lam.
    dd, m01 = F[23:25]
    t1 = F[25]
    t3 = F[26]
    hb = F[27]
    np.multiply(xk, m2, out=t1)
    np.subtract(t1, c4, out=t3)
    np.subtract(t3, c4, out=dd)
    np.multiply(dd, xk, out=dd)
    np.add(dd, c0, out=dd)  # m00 = u^T B u
    np.multiply(dd, sr, out=dd)
    np.multiply(beta, _HALF, out=hb)
    np.add(dd, hb, out=dd)
    np.multiply(t3, yk, out=m01)
    np.multiply(xk, c5, out=t)
    np.subtract(c3, t, out=t)
    np.add(m01, t, out=m01)
    np.multiply(m01, sr, out=m01)
    np.copysign(_DD_NUDGE, dd, out=t)
    np.add(dd, t, out=dd)
    h = F[28]  # half the gap of the pair
    np.square(dd, out=h)
    np.square(m01, out=t)
    np.add(h, t, out=h)
    np.sqrt(h, out=h)
    # Eigenvector of the larger eigenvalue: (h + |m01| + dd, sign(m01) (h + |m01| - dd)) is the
    # sign-aligned sum of the two textbook candidates (h + dd, m01) and (m01, h - dd); it has
    # no cancellation and squared norm 4 h (h + |m01|).
    hpa = F[25]
    np.abs(m01, out=hpa)
    np.add(hpa, h, out=hpa)
    CS = F[37:39]
    cs, sn = CS
    np.add(hpa, dd, out=cs)
    np.subtract(hpa, dd, out=sn)
    np.copysign(sn, m01, out=sn)
    np.multiply(hpa, h, out=t)
    np.sqrt(t, out=t)
    np.divide(_HALF, t, out=t)
    np.multiply(CS, t, out=CS)

    # --- eigenvalues in ascending order ------------------------------------------------------
    E = F[0:3]
    e0, e1, e2 = E
    np.subtract(h, hb, out=e1)
    np.multiply(e1, sr, out=e1)
    np.add(hb, h, out=t)
    np.multiply(t, sr, out=t)
    np.negative(t, out=t)
    np.maximum(t, lam, out=e2)
    np.minimum(t, lam, out=e0)
    np.add(E, q, out=E)
    if rescaled is not None:
        idx, sel, ex1, ex2, qs, scalar = rescaled
        with np.errstate(over="ignore", invalid="ignore"):
            q_true = np.ldexp(qs, ex1)
            wr = np.ldexp(E[:, sel], ex1 + ex2) + q_true
        wr[:, scalar] = q_true[scalar]
        E[:, sel] = wr

    # --- eigenvectors -------------------------------------------------------------------------
    # Ascending order is [y-, y+, v] when lam is the largest eigenvalue and [v, y+, y-] when it is
    # the smallest. y+ = cs u + sn w (middle column) and y- = eps (sn u - cs w) with eps = s sr,
    # which makes det(V) = +1 in both cases; fm then swaps v and y- between the outer columns.
    # With u, w written in terms of v (see above), both need only a few products per component.
    Z = F[39:48].reshape(3, 3, n)  # [component, column, row]
    ap = F[3]
    np.multiply(cs, xk, out=ap)
    np.multiply(sn, yk, out=t)
    np.add(ap, t, out=ap)
    np.multiply(ap, s, out=ap)
    np.multiply(ap, vx, out=Z[0, 1])
    np.subtract(Z[0, 1], cs, out=Z[0, 1])
    np.multiply(ap, vy, out=Z[1, 1])
    np.subtract(Z[1, 1], sn, out=Z[1, 1])
    np.multiply(ap, sig, out=Z[2, 1])
    bm = F[4]
    np.multiply(sn, xk, out=bm)
    np.multiply(cs, yk, out=t)
    np.subtract(bm, t, out=bm)
    np.multiply(bm, sr, out=bm)
    ep = F[5]
    np.multiply(s, sr, out=ep)
    np.multiply(CS, ep, out=CS)
    Ym = F[7:10]
    np.multiply(bm, vx, out=Ym[0])
    np.subtract(Ym[0], sn, out=Ym[0])
    np.multiply(bm, vy, out=Ym[1])
    np.add(Ym[1], cs, out=Ym[1])
    np.multiply(bm, sig, out=Ym[2])
    D3 = F[10:13]
    np.subtract(V3, Ym, out=D3)
    np.multiply(D3, fm, out=D3)
    np.add(Ym, D3, out=Z[:, 0])
    np.subtract(V3, D3, out=Z[:, 2])
    if rescaled is not None:
        # Any basis is right for a multiple of the identity; return the one LAPACK returns.
        idx, scalar = rescaled[0], rescaled[-1]
        Z[:, :, idx[scalar]] = np.eye(3)[:, :, None]
    return E, Z


def eigh3(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and eigenvectors of real symmetric 3x3 matrices given by unique components.

    Closed-form, vectorised counterpart of :func:`numpy.linalg.eigh` for stacks of symmetric 3x3
    matrices; see the module docstring for the method and its accuracy.

    Parameters
    ----------
    a : array_like, shape (N, 6) or (6,)
        Unique components of each matrix in the order ``(xx, yy, zz, xy, xz, yz)``, i.e. the
        matrix ``[[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]``. Any leading batch shape
        ``(..., 6)`` is accepted. Converted to float64.

    Returns
    -------
    w : ndarray, shape (N, 3) or (3,)
        Eigenvalues in ascending order.
    v : ndarray, shape (N, 3, 3) or (3, 3)
        Eigenvectors as columns: ``v[n, :, k]`` is the unit eigenvector of ``w[n, k]``, as for
        :func:`numpy.linalg.eigh`. Each ``v[n]`` is a proper rotation (orthonormal columns,
        determinant +1). For repeated eigenvalues the corresponding columns are an arbitrary
        orthonormal basis of the eigenspace (the identity for multiples of the identity). Both
        outputs are C-contiguous.

    Raises
    ------
    ValueError
        If the last axis of ``a`` does not have length 6.
    TypeError
        If ``a`` is complex.

    Notes
    -----
    Rows containing NaN or infinity produce NaN in their outputs (no exception is raised).

    Examples
    --------
    >>> w, v = eigh3([2.0, 2.0, 3.0, 1.0, 0.0, 0.0])
    >>> w
    array([1., 3., 3.])
    """
    a = np.asarray(a)
    if np.iscomplexobj(a):
        raise TypeError("eigh3 expects real symmetric matrices")
    a = a.astype(np.float64, copy=False)
    if a.ndim == 0 or a.shape[-1] != 6:
        raise ValueError(f"expected shape (..., 6) of (xx, yy, zz, xy, xz, yz), got {a.shape}")
    lead = a.shape[:-1]
    rows = a.reshape(-1, 6)
    n = rows.shape[0]
    w = np.empty((n, 3))
    v = np.empty((n, 3, 3))
    if n:
        work = np.empty((N_WORK_ROWS, min(n, CHUNK)))
        for i in range(0, n, CHUNK):
            j = min(i + CHUNK, n)
            e, z = solve_components(rows[i:j].T, work)
            # Writing the strided output directly beats a separate transposing copy for the 3
            # eigenvalues; for the 9 components of v it is the other way round.
            w[i:j].T[:] = e
            np.copyto(v[i:j].reshape(-1, 9), z.reshape(9, -1).T)
    return w.reshape(*lead, 3), v.reshape(*lead, 3, 3)
