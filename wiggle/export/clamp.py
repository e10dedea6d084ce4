"""``--clamp``: make a failing profile exportable, and say exactly what changed.

Two steps, on the output samples:

1. Eigenvalue clamping: samples with a principal stiffness outside ``[lo, hi]`` (the
   intersection of the parameters' and the target's bounds) get ``V clip(Λ, lo, hi) Vᵀ``;
   the others are left bit for bit. This also repairs non-positive-definite samples.
2. Rate limiting, for the Kronander & Billard condition at a fixed
   ``α = ALPHA_FRACTION · min_t λ_min(D̃)`` (a large α leaves the most room for increases:
   for a scalar stiffness the condition is about ``k̇ < 2αk / (1 + αζ/√k)``). A forward pass
   keeps every interval satisfying ``λ_max(K̇ + αḊ − 2αK) ≤ −δ`` with a small safety margin
   ``δ = DELTA_FRACTION · 2α λ_min(K̃)``: where the next sample would break it, that sample
   is moved from the previous (already limited) value toward its target by the largest
   feasible fraction ``s`` (bisection on ``K_prev + s (K_target − K_prev)``; ``s = 0``
   always satisfies it). The profile then lags behind a stiffness increase and rejoins it as
   soon as the condition allows. Decreases are never slowed except within a sample that also
   increases along another axis.

The check is re-run afterwards (iterating with the new best α if it still failed, which
rounding alone could cause). Convex combinations keep the eigenvalues within the clamped
range, so step 2 never undoes step 1 and ``α`` stays below ``λ_min(D̃)``.

Shapes: ``t (N,)`` s; stiffness ``(N, 3, 3)`` N/m. Changes are measured as the spectral norm
of ``K_new − K_old``, N/m.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wiggle.export.checks import BOUND_RTOL, Span, sample_spans
from wiggle.export.damping import DampingModel
from wiggle.export.stability import interval_margin, kronander_billard, rates
from wiggle.method.spd import spectral_norm, symmetrise

ALPHA_FRACTION = 0.9
DELTA_FRACTION = 1e-3
BISECTION_STEPS = 30
MAX_ITERATIONS = 5


@dataclass(frozen=True)
class ClampReport:
    """What ``--clamp`` changed.

    Attributes
    ----------
    lo, hi : the eigenvalue bounds applied, N/m.
    clamped_samples, clamped_max_change_n_per_m, clamped_spans : eigenvalue clamping.
    limited_samples, limited_max_change_n_per_m, limited_spans : rate limiting
        (change relative to the clamped profile).
    changed_samples, max_change_n_per_m : both steps together, relative to the input.
    alpha : the α the rate limit was made for, 1/s (None when no limiting was needed).
    iterations : rate-limiting passes run.
    """

    lo: float
    hi: float
    clamped_samples: int
    clamped_max_change_n_per_m: float
    clamped_spans: tuple[Span, ...]
    limited_samples: int
    limited_max_change_n_per_m: float
    limited_spans: tuple[Span, ...]
    changed_samples: int
    max_change_n_per_m: float
    alpha: float | None
    iterations: int

    def as_dict(self) -> dict[str, object]:
        return {
            "bounds_n_per_m": [self.lo, self.hi],
            "eigenvalue_clamp": {
                "samples": self.clamped_samples,
                "max_change_n_per_m": self.clamped_max_change_n_per_m,
                "spans_s": [[s.start_s, s.end_s] for s in self.clamped_spans],
            },
            "rate_limit": {
                "samples": self.limited_samples,
                "max_change_n_per_m": self.limited_max_change_n_per_m,
                "spans_s": [[s.start_s, s.end_s] for s in self.limited_spans],
                "alpha_per_s": self.alpha,
                "iterations": self.iterations,
            },
            "changed_samples": self.changed_samples,
            "max_change_n_per_m": self.max_change_n_per_m,
            "change_measure": "spectral norm of K_new - K_old",
        }


def clamp_eigenvalues(k: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip the eigenvalues of ``k`` (N, 3, 3) to ``[lo, hi]``; untouched where inside.

    Returns
    -------
    (k_new, changed): changed is an (N,) bool mask.
    """
    lam, vec = np.linalg.eigh(k)
    # The same tolerance as the bounds check: rounding just outside a bound is no violation,
    # and clamping it would report thousands of "changed" samples that did not change.
    tol = BOUND_RTOL * max(abs(lo), abs(hi))
    changed = (lam.min(axis=1) < lo - tol) | (lam.max(axis=1) > hi + tol)
    out = k.copy()
    if changed.any():
        clipped = np.clip(lam[changed], lo, hi)
        v = vec[changed]
        out[changed] = symmetrise((v * clipped[:, None, :]) @ np.swapaxes(v, 1, 2))
    return out, changed


def rate_limit(
    t: np.ndarray, k: np.ndarray, model: DampingModel, alpha: float
) -> tuple[np.ndarray, np.ndarray]:
    """Forward-pass rate limit of ``k`` for the condition at ``alpha`` (module docstring).

    Returns
    -------
    (k_new, changed): changed is an (N,) bool mask.
    """
    unit: Callable[[np.ndarray], np.ndarray] = model.unit_mass
    k_unit = unit(k)
    delta = DELTA_FRACTION * 2.0 * alpha * float(np.linalg.eigvalsh(k_unit)[:, 0].min())
    d_unit = unit(model.damping(k))
    bad = interval_margin(rates(t, k_unit, d_unit), alpha) > -delta
    out = k.copy()
    changed = np.zeros(len(t), dtype=bool)

    def margin(ka: np.ndarray, kb: np.ndarray, dt: float, i: int) -> float:
        pair = np.stack([ka, kb])
        m = model.at(slice(i, i + 2))  # an inertia that changes along the path: its two
        ku = m.unit_mass(pair)
        du = m.unit_mass(m.damping(pair))
        return float(interval_margin(rates(np.array([0.0, dt]), ku, du), alpha)[0])

    i = int(np.argmax(bad)) if bad.any() else len(t) - 1
    while i < len(t) - 1:
        dt = float(t[i + 1] - t[i])
        target = k[i + 1]
        if not changed[i] and not bad[i]:
            # back on the original profile: jump to the next original violation
            later = np.flatnonzero(bad[i:])
            if not len(later):
                break
            i += int(later[0])
            continue
        if margin(out[i], target, dt, i) <= -delta:
            out[i + 1] = target
        else:
            lo_s, hi_s = 0.0, 1.0
            for _ in range(BISECTION_STEPS):
                mid = 0.5 * (lo_s + hi_s)
                if margin(out[i], out[i] + mid * (target - out[i]), dt, i) <= -delta:
                    lo_s = mid
                else:
                    hi_s = mid
            out[i + 1] = symmetrise(out[i] + lo_s * (target - out[i]))
            changed[i + 1] = True
        i += 1
    return out, changed


def clamp_profile(
    t: np.ndarray, k: np.ndarray, model: DampingModel, lo: float, hi: float
) -> tuple[np.ndarray, ClampReport]:
    """Clamp eigenvalues to ``[lo, hi]`` N/m, then rate-limit until the stability condition
    holds. ``t`` (N,) s strictly increasing, ``k`` (N, 3, 3) symmetric N/m."""
    clamped, clamped_mask = clamp_eigenvalues(k, lo, hi)
    clamp_change = spectral_norm(clamped - k)
    current = clamped
    alpha: float | None = None
    iterations = 0
    if len(t) >= 2:
        res = kronander_billard(
            t, model.unit_mass(current), model.unit_mass(model.damping(current))
        )
        a = ALPHA_FRACTION * res.alpha_max
        while not res.stable and iterations < MAX_ITERATIONS:
            iterations += 1
            alpha = a
            current, _ = rate_limit(t, current, model, a)
            res = kronander_billard(
                t, model.unit_mass(current), model.unit_mass(model.damping(current))
            )
            a = res.alpha
    limit_change = spectral_norm(current - clamped)
    total_change = spectral_norm(current - k)
    limited_mask = limit_change > 0
    changed_mask = total_change > 0
    return current, ClampReport(
        lo=lo,
        hi=hi,
        clamped_samples=int(clamped_mask.sum()),
        clamped_max_change_n_per_m=float(clamp_change.max(initial=0.0)),
        clamped_spans=sample_spans(t, clamped_mask),
        limited_samples=int(limited_mask.sum()),
        limited_max_change_n_per_m=float(limit_change.max(initial=0.0)),
        limited_spans=sample_spans(t, limited_mask),
        changed_samples=int(changed_mask.sum()),
        max_change_n_per_m=float(total_change.max(initial=0.0)),
        alpha=alpha,
        iterations=iterations,
    )
