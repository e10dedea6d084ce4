"""Time scaling and resampling of a stiffness profile onto a controller's time grid.

Time scaling: the demonstration is replayed ``F`` times slower, ``t' = F · t`` (``F > 1``
slower, ``F < 1`` faster; the time origin is kept, so ``t = 0`` stays at 0). Stiffness and
position values are unchanged, their rates of change divided by ``F``.

Resampling to ``rate_hz`` (in the scaled time): the grid is ``t'_0 + k / rate_hz`` for
``k = 0, 1, …`` up to the last sample. Between neighbouring samples ``i`` and ``i + 1`` at
fraction ``w``:

* stiffness, log-Euclidean: ``K(w) = expm((1 − w) logm(K_i) + w logm(K_{i+1}))`` (via eigh),
  which is SPD by construction and keeps the eigenvalues within the neighbours' range (so it
  never leaves the bounds the samples respect);
* position, linear;
* orientation (the equilibrium pose's, when known), slerp;
* haptic stiffness (device side, carried for json/npz only), linear: never sent to a robot,
  and robust to a degenerate haptic matrix.

A grid point within :data:`HIT_TOL` output periods of a source sample *is* that sample: its
time and values are copied bit for bit, not interpolated.

Shapes: ``t (N,)`` s, ``position (N, 3)`` m, stiffness ``(N, 3, 3)`` N/m, row-major.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wiggle.limits import MAX_EXPORT_SAMPLES
from wiggle.method.rotations import continuous_quaternions, slerp
from wiggle.method.spd import expm_sym, logm_spd

#: A grid point this close to a source sample, in output periods, takes the sample exactly.
HIT_TOL = 1e-6


@dataclass(frozen=True)
class Samples:
    """A profile on some time grid.

    Attributes
    ----------
    t : (N,) s, strictly increasing.
    position : (N, 3) m, equilibrium point, base frame.
    stiffness : (N, 3, 3) N/m.
    haptic_stiffness : (N, 3, 3) N/m, what the operator felt (carried for json/npz).
    valid : (N,) bool, false during warm-up (an interpolated sample is valid when both
        neighbours are).
    source_index : (N,) int, the source sample a point copies, or -1 when interpolated.
    orientation : (N, 4) equilibrium orientation, quaternion (x, y, z, w), base frame,
        sign-continuous; None when unknown.
    """

    t: np.ndarray
    position: np.ndarray
    stiffness: np.ndarray
    haptic_stiffness: np.ndarray
    valid: np.ndarray
    source_index: np.ndarray
    orientation: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    def take(self, mask: np.ndarray) -> Samples:
        """The samples where ``mask`` holds."""
        return Samples(
            self.t[mask],
            self.position[mask],
            self.stiffness[mask],
            self.haptic_stiffness[mask],
            self.valid[mask],
            self.source_index[mask],
            None if self.orientation is None else self.orientation[mask],
        )


def time_scaled(s: Samples, factor: float) -> Samples:
    """``t' = factor · t`` (``factor > 1``: replayed slower). Values are untouched."""
    if factor == 1.0:
        return s
    return Samples(
        s.t * factor,
        s.position,
        s.stiffness,
        s.haptic_stiffness,
        s.valid,
        s.source_index,
        s.orientation,
    )


def with_ramp_in(s: Samples, duration_s: float, rate_hz: float, k_start: np.ndarray) -> Samples:
    """``s`` with a ramp of ``duration_s`` s at ``rate_hz`` prepended: the stiffness goes
    linearly (a convex combination: SPD throughout) from ``k_start`` (3, 3) N/m, the
    controller's state when it starts, to ``s``'s first K, at the first pose. The ramp takes
    the times just before ``s.t[0]`` (the profile keeps its own); its samples copy no
    source sample (``source_index`` -1) and count as valid."""
    n = max(1, math.ceil(duration_s * rate_hz - HIT_TOL))
    share = (np.arange(n) / n)[:, None, None]
    k = (1.0 - share) * np.asarray(k_start, dtype=float) + share * s.stiffness[0]
    t = s.t[0] - (n - np.arange(n)) / rate_hz
    return Samples(
        np.concatenate([t, s.t]),
        np.concatenate([np.repeat(s.position[:1], n, axis=0), s.position]),
        np.concatenate([k, s.stiffness]),
        np.concatenate([np.repeat(s.haptic_stiffness[:1], n, axis=0), s.haptic_stiffness]),
        np.concatenate([np.ones(n, dtype=bool), s.valid]),
        np.concatenate([np.full(n, -1), s.source_index]),
        None
        if s.orientation is None
        else np.concatenate([np.repeat(s.orientation[:1], n, axis=0), s.orientation]),
    )


def with_hold(s: Samples, duration_s: float, rate_hz: float) -> Samples:
    """``s`` with its last sample held ``duration_s`` s at ``rate_hz`` after it: the same
    pose, K and orientation at the times just after ``s.t[-1]``, so a controller that latches
    the last message ends standing still there (its reference's twist zero). The held
    samples copy no source sample (``source_index`` -1) and are valid."""
    n = max(1, math.ceil(duration_s * rate_hz - HIT_TOL))
    t = s.t[-1] + (1 + np.arange(n)) / rate_hz
    last = lambda a: np.repeat(a[-1:], n, axis=0)  # noqa: E731
    return Samples(
        np.concatenate([s.t, t]),
        np.concatenate([s.position, last(s.position)]),
        np.concatenate([s.stiffness, last(s.stiffness)]),
        np.concatenate([s.haptic_stiffness, last(s.haptic_stiffness)]),
        np.concatenate([s.valid, np.ones(n, dtype=bool)]),
        np.concatenate([s.source_index, np.full(n, -1)]),
        None if s.orientation is None else np.concatenate([s.orientation, last(s.orientation)]),
    )


def output_grid(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """``t_0 + k / rate_hz`` for every ``k`` with the point not after ``t[-1]`` (s)."""
    span = float(t[-1] - t[0])
    rows = span * rate_hz
    if not rows < MAX_EXPORT_SAMPLES:  # before allocating: a typo must not fill the memory
        raise ValueError(
            f"--rate: {rate_hz:g} Hz over {span:g} s is {rows:.3g} samples, more than the "
            f"limit of {MAX_EXPORT_SAMPLES:g}"
        )
    n = int(np.floor(rows + HIT_TOL)) + 1
    # k / rate rather than k * (1 / rate): exact for grids that share a rational step.
    return t[0] + np.arange(n) / rate_hz


def resample(s: Samples, rate_hz: float) -> Samples:
    """``s`` on the grid :func:`output_grid` (module docstring for the interpolation).

    ``s.source_index`` of the result names the source samples hit exactly.
    """
    t_src = s.t
    t_out = output_grid(t_src, rate_hz)
    n = len(t_src)
    if n == 1:
        return s
    tol = HIT_TOL / rate_hz
    i = np.clip(np.searchsorted(t_src, t_out, side="right") - 1, 0, n - 2)
    w = (t_out - t_src[i]) / (t_src[i + 1] - t_src[i])
    hit = np.full(len(t_out), -1, dtype=np.int64)
    near = np.abs(t_out - t_src[i]) <= tol
    hit[near] = i[near]
    near_next = (hit < 0) & (np.abs(t_out - t_src[i + 1]) <= tol)
    hit[near_next] = i[near_next] + 1
    inter = hit < 0

    t_res = np.where(inter, t_out, t_src[np.maximum(hit, 0)])
    position = s.position[np.maximum(hit, 0)].copy()
    stiffness = s.stiffness[np.maximum(hit, 0)].copy()
    haptic = s.haptic_stiffness[np.maximum(hit, 0)].copy()
    valid = s.valid[np.maximum(hit, 0)].copy()
    if inter.any():
        ii, ww = i[inter], w[inter]
        position[inter] = (1.0 - ww)[:, None] * s.position[ii] + ww[:, None] * s.position[ii + 1]
        # only the neighbours actually used are taken to the log domain
        used = np.unique(np.concatenate([ii, ii + 1]))
        slot = np.searchsorted(used, ii)
        logs = logm_spd(s.stiffness[used])
        blend = (1.0 - ww)[:, None, None] * logs[slot] + ww[:, None, None] * logs[slot + 1]
        stiffness[inter] = expm_sym(blend)
        w3 = ww[:, None, None]
        haptic[inter] = (1.0 - w3) * s.haptic_stiffness[ii] + w3 * s.haptic_stiffness[ii + 1]
        valid[inter] = s.valid[ii] & s.valid[ii + 1]
    source = np.where(hit >= 0, s.source_index[np.maximum(hit, 0)], -1)
    orientation = None
    if s.orientation is not None:
        # slerp returns a knot exactly where a grid point takes a source sample's time
        orientation = continuous_quaternions(slerp(t_src, s.orientation, t_res))
    return Samples(t_res, position, stiffness, haptic, valid, source, orientation)
