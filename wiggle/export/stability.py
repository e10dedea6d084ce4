"""The Kronander & Billard (2016) stability condition for variable impedance.

For ``ẍ + D(t) ẋ + K(t) x = 0`` (unit mass, K and D symmetric positive definite), the system
is globally uniformly asymptotically stable if there is an ``α`` with

    0 < α < λ_min(D(t))   and   K̇(t) + α Ḋ(t) − 2 α K(t) ≺ 0   for all t

(Kronander & Billard, "Stability considerations for variable impedance control", IEEE T-RO
32(5), 2016, with the Lyapunov function ``½ (ẋ + αx)ᵀ(ẋ + αx) + ½ xᵀ(K + αD − α²I)x``).

For a constant inertia ``M = L Lᵀ`` the condition is applied in the coordinates ``y = Lᵀ x``
where the inertia is the identity: ``K̃ = L⁻¹ K L⁻ᵀ``, ``D̃ = L⁻¹ D L⁻ᵀ``. The matrix
inequality is invariant under this congruence; only the bound on α (``λ_min(D̃)``) and the
scale of the margin change. With the default 1 kg it is the unit-mass condition verbatim.

On samples: K and D are taken piecewise linear between the output samples, so on interval
``[t_i, t_{i+1}]`` the rates are the finite differences ``ΔK/Δt``, ``ΔD/Δt`` and the matrix
``K̇ + αḊ − 2αK(t)`` is affine in ``t``; its largest eigenvalue is convex, so checking both
ends of each interval is exact for that model.

``f(α) = max_i λ_max(K̇_i + α Ḋ_i − 2α K(t))`` is a maximum of convex functions of α, hence
convex: a golden-section search over ``(0, min_t λ_min(D̃))`` finds its minimum (with a
closed-form eigenvalue for speed; the verdict at the best α uses ``eigvalsh``). The
*margin* is that minimum, in 1/s³ (N/(m·s) per kg; N/(m·s) for the unit mass): negative
means stable, and the best α is reported with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wiggle.method.spd import lambda_max_sym6, sym6

#: Golden-section search stops when the bracket is this fraction of (0, α_max).
ALPHA_RTOL = 1e-6
#: α stays this fraction inside (0, α_max): the condition needs α < λ_min(D) strictly.
ALPHA_INSET = 1e-6

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class StabilityResult:
    """The condition evaluated on a sampled profile.

    Attributes
    ----------
    stable : the margin is negative.
    alpha : the best α found, 1/s.
    alpha_max : ``min_t λ_min(D̃)``, 1/s (α must stay below it).
    margin : ``max_i λ_max`` at the best α, 1/s³ (negative = stable).
    interval_margin : (N − 1,) largest eigenvalue on each interval at the best α.
    """

    stable: bool
    alpha: float
    alpha_max: float
    margin: float
    interval_margin: np.ndarray


@dataclass(frozen=True)
class Rates:
    """Finite differences on the intervals of a sampled profile (unit-mass coordinates).

    Attributes
    ----------
    k_dot, d_dot : (N − 1, 3, 3) ``ΔK/Δt``, ``ΔD/Δt``.
    k_start, k_end : (N − 1, 3, 3) K at the two ends of each interval.
    """

    k_dot: np.ndarray
    d_dot: np.ndarray
    k_start: np.ndarray
    k_end: np.ndarray

    def entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The four arrays as contiguous (6, N − 1) symmetric entries (fast path)."""
        return sym6(self.k_dot), sym6(self.d_dot), sym6(self.k_start), sym6(self.k_end)


def rates(t: np.ndarray, k: np.ndarray, d: np.ndarray) -> Rates:
    """Interval rates of ``k``, ``d`` (N, 3, 3) on times ``t`` (N,) s."""
    dt = np.diff(t)[:, None, None]
    return Rates(np.diff(k, axis=0) / dt, np.diff(d, axis=0) / dt, k[:-1], k[1:])


def interval_margin(r: Rates, alpha: float) -> np.ndarray:
    """``λ_max(K̇ + αḊ − 2αK)`` per interval, the worse of its two ends, (N − 1,)."""
    base = r.k_dot + alpha * r.d_dot
    start = np.linalg.eigvalsh(base - 2.0 * alpha * r.k_start)[:, -1]
    end = np.linalg.eigvalsh(base - 2.0 * alpha * r.k_end)[:, -1]
    return np.maximum(start, end)


def _fast_worst(entries: tuple[np.ndarray, ...], alpha: float) -> float:
    """``max_i`` of :func:`interval_margin` with the closed-form eigenvalue (α search)."""
    kd, dd, ks, ke = entries
    base = kd + alpha * dd
    start = lambda_max_sym6(base - (2.0 * alpha) * ks)
    end = lambda_max_sym6(base - (2.0 * alpha) * ke)
    return float(max(start.max(), end.max()))


def kronander_billard(t: np.ndarray, k: np.ndarray, d: np.ndarray) -> StabilityResult:
    """Search α and evaluate the condition (module docstring).

    Parameters
    ----------
    t : (N,) s, strictly increasing, N >= 2.
    k, d : (N, 3, 3) SPD stiffness and damping, already in unit-mass coordinates.
    """
    alpha_max = float(np.min(np.linalg.eigvalsh(d)[:, 0]))
    r = rates(t, k, d)
    lo, hi = alpha_max * ALPHA_INSET, alpha_max * (1.0 - ALPHA_INSET)

    entries = r.entries()

    def f(a: float) -> float:
        return _fast_worst(entries, a)

    a, b = lo, hi
    c, e = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fe = f(c), f(e)
    while b - a > ALPHA_RTOL * alpha_max:
        if fc <= fe:
            b, e, fe = e, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, e, fe
            e = a + _GOLDEN * (b - a)
            fe = f(e)
    # the ends of the bracket too: f is often monotone (best α at the edge)
    candidates = [(fc, c), (fe, e), (f(lo), lo), (f(hi), hi)]
    _, alpha = min(candidates)
    per_interval = interval_margin(r, alpha)
    margin = float(np.max(per_interval))
    return StabilityResult(margin < 0, alpha, alpha_max, margin, per_interval)
