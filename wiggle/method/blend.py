"""Log-Euclidean operations on stiffness along time: blends, spans, low-pass, interpolation.

Stiffness matrices are symmetric positive definite; averaging them entry by entry can pass
through matrices of lower determinant (the "swelling" of Euclidean means) and does not
commute with inversion. The log-Euclidean mean ``expm(sum_i w_i logm K_i)`` (Arsigny et al.,
"Log-Euclidean metrics for fast and simple calculus on diffusion tensors", MRM 56(2), 2006)
stays SPD, is invariant under inversion (compliance and stiffness blend alike), and keeps
eigenvalues inside the range of the inputs' (so a blend of profiles within
``[K_min, K_max]`` stays within it). Every function takes (N, 3, 3) arrays in N/m, row-major,
base frame, and times in s.
"""

from __future__ import annotations

import numpy as np

from wiggle.method.spd import expm_sym, logm_spd


def blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``expm((1 - w) logm A + w logm B)`` row by row: A at ``w = 0``, B at ``w = 1``.

    Parameters
    ----------
    a, b : (N, 3, 3) SPD.
    w : (N,) weights in [0, 1]. Rows with ``w == 0`` or ``w == 1`` are A's or B's exactly.
    """
    w = np.asarray(w, dtype=np.float64)
    out = np.array(a, dtype=np.float64, copy=True)
    out[w >= 1.0] = b[w >= 1.0]
    mid = (w > 0.0) & (w < 1.0)
    if mid.any():
        wm = w[mid, None, None]
        out[mid] = expm_sym((1.0 - wm) * logm_spd(a[mid]) + wm * logm_spd(b[mid]))
    return out


def span_weight(t: np.ndarray, t0: float, t1: float, ramp_s: float) -> np.ndarray:
    """(N,) weight of a span's content: 0 outside ``[t0, t1]``, rising linearly over the
    first ``ramp_s`` seconds inside it and falling over the last ``ramp_s``, 1 between.

    One window is the natural ramp: a window that starts at ``t0`` holds the span's samples
    only from ``t0 + T`` on, so the blend follows how much of the window is the span.
    """
    t = np.asarray(t, dtype=np.float64)
    if ramp_s <= 0:
        return ((t >= t0) & (t <= t1)).astype(np.float64)
    return np.clip(np.minimum(t - t0, t1 - t) / ramp_s, 0.0, 1.0)


def interpolate(t_knots: np.ndarray, k_knots: np.ndarray, t: np.ndarray) -> np.ndarray:
    """K at times ``t``, log-Euclidean linear between the knots, held beyond the ends.

    A time equal to a knot's gives that knot's matrix exactly.
    """
    t_knots = np.asarray(t_knots, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    hi = np.clip(np.searchsorted(t_knots, t, side="left"), 0, len(t_knots) - 1)
    exact = t_knots[hi] == t
    lo = np.clip(hi - 1, 0, len(t_knots) - 1)
    span = t_knots[hi] - t_knots[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (t - t_knots[lo]) / span, 0.0)
    w = np.where(exact, 1.0, np.clip(w, 0.0, 1.0))
    return blend(k_knots[lo], k_knots[hi], w)


def low_pass(t: np.ndarray, k: np.ndarray, seconds: float) -> np.ndarray:
    """Log-Euclidean moving average over ``seconds``: the mean of ``logm K`` over the rows
    within ``seconds / 2`` of each row (centred: no lag), mapped back with ``expm``.

    O(N) by cumulative sums; on uneven sampling each row is averaged over the rows of its
    own time window. ``seconds = 0`` returns ``k`` unchanged.
    """
    if seconds <= 0:
        return np.array(k, dtype=np.float64, copy=True)
    t = np.asarray(t, dtype=np.float64)
    logs = logm_spd(np.asarray(k, dtype=np.float64)).reshape(len(t), 9)
    csum = np.concatenate([np.zeros((1, 9)), np.cumsum(logs, axis=0)])
    lo = np.searchsorted(t, t - seconds / 2, side="left")
    hi = np.searchsorted(t, t + seconds / 2, side="right")
    mean = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    mean = mean.reshape(len(t), 3, 3)
    return expm_sym(0.5 * (mean + np.swapaxes(mean, -1, -2)))
