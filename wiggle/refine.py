"""Refine an earlier profile: ``wiggle record --prior PROFILE``.

Section III-B of the paper: "when a fixed stiffness is set (e.g. from earlier
demonstrations), it also allows users to feel and improve upon the earlier commanded
stiffness." While recording with a prior, the operator feels and sees the prior's K along
the trajectory, and overwrites it only while holding button 2 ("record", bit 1 of the
buttons). The session stores the prior's path and SHA-256 (attributes ``prior``,
``prior_sha256``) and each overwrite span as the events ``overwrite_start`` (the first
tick the button is held) and ``overwrite_end`` (the first tick it is released).

The blend, the same in the live loop and in ``compute`` (:class:`OverwriteBlend`, one tick
or row at a time): ``K = expm((1 - w) logm K_prior + w logm K_new)`` with the weight ``w``
of the new demonstration

- rising from 0 to 1 over one window ``T`` after the press (the window fills with the new
  wiggle: at ``t_s + T`` it holds nothing else), and
- after the release, falling from its last value to 0 over one window, with ``K_new`` held
  at its value on the last tick inside the span (later windows hold samples of no
  demonstration).

A span pressed again before the weight has fallen to 0 goes on from the weight left,
``w = min(1, w_0 + (t - t_s) / T)``, and its new part moves from the held one to the live
one over the same window: ``logm K_new = a N_held + (1 - a) logm K_live`` with
``a = min(1, w_0 max(0, 1 - (t - t_s) / T) / w)``, 1 at the press (where ``K_new`` is the
held one) and 0 one window later. So ``K`` has no step at any border, however close the
spans. Outside spans and their ramps ``K`` is the prior's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.files.csv_import import Trajectory
from wiggle.files.profile import Profile, read_profile
from wiggle.files.profile_columns import columns_at, columns_from_stiffness
from wiggle.files.provenance import file_sha256
from wiggle.files.session import Events
from wiggle.method.spd import expm_sym, logm_spd
from wiggle.params import Params

#: bit 1: button 2 held = overwrite the prior ("record")
BUTTON_OVERWRITE = 2
OVERWRITE_START, OVERWRITE_END = "overwrite_start", "overwrite_end"
_DERIVED = ("stiffness", "axes", "rotation", "valid", "haptic_stiffness", "covariance")


#: How far two demonstrations' paths may lie apart and still be the same trajectory, m (a
#: retake and its prior; ``compose`` and ``edit --splice`` use it too).
PATH_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class Prior:
    """A prior profile, ready to be read at any time (live: one tick; compute: rows)."""

    path: Path
    sha256: str
    profile: Profile
    params: Params
    _logs: np.ndarray  # (N, 3, 3) logm K of its rows, for the live interpolation

    @classmethod
    def load(cls, path: str | Path, sha256: str | None = None) -> Prior:
        """Read the prior; with ``sha256`` (what a session stored), refuse a changed file.

        Raises
        ------
        InputError
            for an unreadable profile, or one whose SHA-256 is not ``sha256``.
        """
        path = Path(path)
        if sha256 is not None:
            if not path.is_file():
                raise InputError(
                    path, "the session's prior profile is not found", "attribute prior"
                )
            actual = file_sha256(path)
            if actual != sha256:
                raise InputError(
                    path,
                    f"the session's prior profile has changed (SHA-256 {actual[:12]}…, the "
                    f"session recorded {sha256[:12]}…)",
                    "attribute prior_sha256",
                )
        profile = read_profile(path)
        if len(profile) < 1:
            raise InputError(path, "prior profile has no rows")
        params = Params.from_dict(profile.info.params, f"{path} (stored)", path)
        return cls(path, sha256 or file_sha256(path), profile, params, logm_spd(profile.stiffness))

    def trajectory(self) -> Trajectory:
        """The path the prior was demonstrated along: its rows' positions (m) and, where it
        has them, orientations (x, y, z, w), at its rows' times (s)."""
        p = self.profile
        orientation = None if p.orientation is None else np.asarray(p.orientation, dtype=float)
        return Trajectory(
            np.asarray(p.t, dtype=float),
            np.asarray(p.position, dtype=float),
            self.path,
            orientation,
        )

    def retake_trajectory(self, given: Trajectory | None) -> Trajectory:
        """What a retake of this prior follows: the prior's own trajectory, or ``given``
        when it lies within :data:`PATH_TOLERANCE_M` of the prior's positions at every row
        (the tolerance ``compose`` and ``edit --splice`` hold paths to).

        Raises
        ------
        InputError
            naming the time and the distance where ``given`` leaves the prior's path.
        """
        if given is None:
            return self.trajectory()
        t = np.asarray(self.profile.t, dtype=float)
        distance = np.linalg.norm(given.at(t) - np.asarray(self.profile.position), axis=1)
        worst = int(np.argmax(distance))
        if distance[worst] > PATH_TOLERANCE_M:
            raise InputError(
                given.path,
                f"is {distance[worst]:.3f} m from the prior's path at {t[worst]:.2f} s "
                f"(tolerance {PATH_TOLERANCE_M:g} m): a retake follows its prior's trajectory "
                "(leave --trajectory out to take it)",
            )
        return given

    def check_bounds(self, params: Params) -> None:
        """Refuse a prior whose stiffness bounds are not the recording's: the refined K
        would leave the session's own ``[K_min, K_max]`` (or not reach it).

        Raises
        ------
        InputError
            naming both bounds.
        """
        a, b = self.params.method, params.method
        mine = (a.k_min_n_per_m, a.k_max_n_per_m)
        theirs = (b.k_min_n_per_m, b.k_max_n_per_m)
        if not np.allclose(mine, theirs, rtol=1e-12, atol=0.0):
            raise InputError(
                self.path,
                f"the prior's stiffness bounds [{mine[0]:g}, {mine[1]:g}] N/m are not this "
                f"recording's [{theirs[0]:g}, {theirs[1]:g}] N/m: record with the parameters "
                "the prior was made with (--params)",
            )

    def stiffness_at(self, t: float) -> np.ndarray:
        """(3, 3) K in N/m at time ``t`` (s): log-Euclidean between rows, held at the ends;
        a row's own K at its time exactly (what :func:`columns_at` gives too)."""
        tk = self.profile.t
        i = int(np.searchsorted(tk, t))
        if i < len(tk) and tk[i] == t:
            return self.profile.stiffness[i]
        if i <= 0:
            return self.profile.stiffness[0]
        if i >= len(tk):
            return self.profile.stiffness[-1]
        w = (t - tk[i - 1]) / (tk[i] - tk[i - 1])
        return expm_sym((1.0 - w) * self._logs[i - 1] + w * self._logs[i])

    def columns_at(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """The prior's columns at times ``t`` (see :func:`wiggle.files.profile_columns.columns_at`)."""
        return columns_at(self.profile, t, self.params)


class OverwriteBlend:
    """The weight of the new demonstration, tick by tick (see the module docstring).

    Parameters
    ----------
    ramp_s : the blend's length, s: one window.
    """

    def __init__(self, ramp_s: float) -> None:
        self.ramp_s = float(ramp_s)
        self._start: float | None = None  # press time of the span we are in
        self._w0 = 0.0  # weight left over from the previous span at the press
        self._w = 0.0
        self._t_in: float | None = None  # the last tick inside a span
        self._w_in = 0.0

    def step(self, t: float, inside: bool) -> tuple[float, float]:
        """(w, a) at tick ``t``: the new demonstration's weight, and the share ``a`` of its
        part that is the held one (the new part of the last tick inside a span: 1 after a
        release; from 1 to 0 over a window in a span pressed again while ``w > 0``)."""
        if inside:
            if self._start is None:
                self._start, self._w0 = t, self._w
            if self.ramp_s <= 0:
                self._t_in, self._w_in, self._w = t, 1.0, 1.0
                return 1.0, 0.0
            rise = (t - self._start) / self.ramp_s
            w = min(1.0, self._w0 + rise)
            a = min(1.0, self._w0 * max(0.0, 1.0 - rise) / w) if w > 0.0 else 0.0
            self._t_in, self._w_in, self._w = t, w, w
            return w, a
        self._start = None
        if self._t_in is None or self.ramp_s <= 0:
            self._w = 0.0
            return 0.0, 0.0
        self._w = self._w_in * max(0.0, 1.0 - (t - self._t_in) / self.ramp_s)
        return self._w, 1.0 if self._w > 0.0 else 0.0


def overwrite_spans(events: Events) -> list[tuple[float, float]]:
    """[t_press, t_release) spans from a session's overwrite events; a span still open at
    the end of the recording ends at +inf."""
    spans: list[tuple[float, float]] = []
    start = None
    for t, kind in zip(events.t, events.kind, strict=True):
        if kind == OVERWRITE_START and start is None:
            start = float(t)
        elif kind == OVERWRITE_END and start is not None:
            spans.append((start, float(t)))
            start = None
    if start is not None:
        spans.append((start, math.inf))
    return spans


class Refinement:
    """``compute`` of a session recorded with a prior: rows in order, chunk by chunk.

    Parameters
    ----------
    prior : the prior (checked against the session's stored SHA-256).
    spans : the overwrite spans.
    ramp_s : one window, s.
    params : the session's parameters (for the derived columns of blended rows).
    """

    def __init__(
        self, prior: Prior, spans: list[tuple[float, float]], ramp_s: float, params: Params
    ) -> None:
        self.prior, self.spans, self.params = prior, spans, params
        self._blend = OverwriteBlend(ramp_s)
        self._parts = NewPart()

    def inside(self, t: np.ndarray) -> np.ndarray:
        """(N,) whether each time lies in an overwrite span."""
        out = np.zeros(len(t), dtype=bool)
        for a, b in self.spans:
            out |= (t >= a) & (t < b)
        return out

    def apply(self, t: np.ndarray, new: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The profile's columns for rows at times ``t`` (in order, after the previous
        call's), from the new demonstration's columns ``new`` (the kernel's)."""
        n = len(t)
        inside = self.inside(t)
        k_new = np.asarray(new["stiffness"])
        out = self.prior.columns_at(t)
        mixed = np.zeros(n, dtype=bool)  # rows whose K is a blend (derived columns again)
        logs = np.zeros((n, 3, 3))  # log K of the mixed rows
        copy = np.zeros(n, dtype=bool)  # rows that are the new demonstration's row itself
        log_prior = None
        for i in range(n):  # scalars only: the very rule the live loop runs
            w, a = self._blend.step(float(t[i]), bool(inside[i]))
            part = self._parts.step(bool(inside[i]), a, k_new[i])
            if w <= 0.0:
                continue
            if w >= 1.0 and a <= 0.0 and inside[i]:
                copy[i] = True
                continue
            if log_prior is None:
                log_prior = logm_spd(out["stiffness"])
            logs[i] = (1.0 - w) * log_prior[i] + w * part()
            mixed[i] = True
        for name in _DERIVED:
            out[name][copy] = np.asarray(new[name])[copy]
        if mixed.any():
            valid = out["valid"][mixed] & np.asarray(new["valid"])[mixed]
            blended = columns_from_stiffness(expm_sym(logs[mixed]), valid, self.params)
            for name in _DERIVED:
                out[name][mixed] = blended[name]
        return out


class NewPart:
    """The new demonstration's part of the blend, ``logm K_new``, tick by tick: the live K
    inside a span, mixed with the held part by ``a`` (:meth:`OverwriteBlend.step`); the
    part of the last tick inside, after a release. Logarithms are taken only when used."""

    def __init__(self) -> None:
        self._before: np.ndarray | None = None  # the held part when this span was pressed
        self._last_k: np.ndarray | None = None  # the live K of the last inside tick (lazy)
        self._last_log: np.ndarray | None = None
        self._was_inside = False

    def step(self, inside: bool, a: float, k_live: np.ndarray):  # type: ignore[no-untyped-def]
        """A function giving ``logm K_new`` (3, 3) at this tick (call it only if needed)."""
        if inside:
            if not self._was_inside:
                self._before = self._held_log()
            self._was_inside = True
            if a > 0.0 and self._before is not None:
                mixed = a * self._before + (1.0 - a) * logm_spd(np.asarray(k_live)[None])[0]
                self._last_k, self._last_log = None, mixed
                return lambda: mixed
            self._last_k, self._last_log = np.array(k_live, copy=True), None
            return self._held_log
        self._was_inside = False
        return self._held_log

    def _held_log(self) -> np.ndarray | None:
        if self._last_log is None and self._last_k is not None:
            self._last_log = logm_spd(self._last_k[None])[0]
        return self._last_log


class LiveRefinement:
    """The live loop's side of the blend: the K the operator sees and feels, tick by tick.

    Parameters
    ----------
    prior : the prior.
    ramp_s : one window, s.
    """

    def __init__(self, prior: Prior, ramp_s: float) -> None:
        self.prior = prior
        self._blend = OverwriteBlend(ramp_s)
        self._parts = NewPart()

    def step(self, t: float, button_held: bool, k_new: np.ndarray) -> tuple[np.ndarray, float]:
        """(K in N/m shown and felt at tick ``t``, the new demonstration's weight)."""
        w, a = self._blend.step(t, button_held)
        part = self._parts.step(button_held, a, k_new)
        k_prior = self.prior.stiffness_at(t)
        if w <= 0.0:
            return k_prior, w
        if w >= 1.0 and a <= 0.0 and button_held:
            return np.array(k_new, copy=True), w
        log_k = (1.0 - w) * logm_spd(k_prior[None])[0] + w * part()
        return expm_sym(log_k[None])[0], w
