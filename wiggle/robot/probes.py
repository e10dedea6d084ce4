"""What a push tells about the arm: realised stiffness, damping ratio and settling time.

A probe is a force step of ``F`` newtons along a unit direction ``u``, held ``T`` seconds at
the tool point. The response is the tool's displacement ``δx(t)`` (m), measured against the
same run without the push (while the profile plays) or against the equilibrium (K frozen),
so that tracking error and the profile's own motion cancel.

* Realised stiffness: the steady displacement ``δx_ss`` (mean over the last tenth of the
  hold) gives one column of the realised compliance ``C = ∂x/∂F``; three orthogonal pushes
  give C and ``K_realised = C⁻¹``. Along a direction alone: ``k_u = F / (uᵀ δx_ss)``.
* Damping ratio: the response along u fitted, by linear least squares, to the
  second-order model ``F(t) = m ÿ + c ẏ + k y`` (``y = uᵀ δx``; ẏ and ÿ by central
  differences), ``ζ = c / (2 sqrt(k m))``; m is the apparent mass along u (kg).
* Settling time: from the step, the time after which ``|y - y_ss|`` stays within 2 % of
  ``|y_ss|``.

Shapes: responses (M, 3) m sampled every ``dt`` s from the step on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The settling band, a share of the steady displacement.
SETTLING_BAND = 0.02
#: The steady displacement is the mean over this last share of the hold.
STEADY_SHARE = 0.1


@dataclass(frozen=True)
class StepResponse:
    """One push analysed along its own direction.

    Attributes
    ----------
    steady_m : (3,) the steady displacement δx_ss, m.
    stiffness_n_per_m : F / (uᵀ δx_ss), N/m.
    damping_ratio : ζ of the fitted second-order model.
    apparent_mass_kg : m of the fitted model, kg.
    settling_s : 2 % settling time, s (the hold's length when it never settled).
    settled : whether it settled within the hold.
    """

    steady_m: np.ndarray
    stiffness_n_per_m: float
    damping_ratio: float
    apparent_mass_kg: float
    settling_s: float
    settled: bool


def analyse_step(
    response: np.ndarray, direction: np.ndarray, force_n: float, dt: float
) -> StepResponse:
    """A push of ``force_n`` along ``direction`` (3,), its response (M, 3) every ``dt`` s."""
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    m = len(response)
    tail = max(2, round(STEADY_SHARE * m))
    steady = response[-tail:].mean(axis=0)
    y = response @ u
    y_ss = float(steady @ u)
    stiffness = force_n / y_ss if y_ss != 0 else float("inf")
    outside = np.flatnonzero(np.abs(y - y_ss) > SETTLING_BAND * abs(y_ss))
    settling = (outside[-1] + 1) * dt if len(outside) else 0.0
    settled = len(outside) == 0 or outside[-1] < m - tail
    zeta, mass = _second_order_fit(y, force_n, dt)
    return StepResponse(steady, stiffness, zeta, mass, float(settling), bool(settled))


def _second_order_fit(y: np.ndarray, force_n: float, dt: float) -> tuple[float, float]:
    """(ζ, m) of ``F = m ÿ + c ẏ + k y`` fitted by least squares over the interior samples."""
    if len(y) < 5:
        return float("nan"), float("nan")
    vel = (y[2:] - y[:-2]) / (2.0 * dt)
    acc = (y[2:] - 2.0 * y[1:-1] + y[:-2]) / dt**2
    a = np.column_stack([acc, vel, y[1:-1]])
    (mass, c, k), *_ = np.linalg.lstsq(a, np.full(len(vel), force_n), rcond=None)
    if not (mass > 0 and k > 0):
        return float("nan"), float(mass)
    return float(c / (2.0 * np.sqrt(k * mass))), float(mass)


def realised_stiffness(columns: np.ndarray, force_n: float) -> np.ndarray:
    """K_realised (3, 3) N/m from the steady displacements (3, 3) m of pushes of ``force_n``
    along x, y and z (row i: the push along axis i), symmetrised."""
    compliance = np.asarray(columns, dtype=float).T / force_n  # column i: ∂x/∂F_i
    k = np.linalg.inv(compliance)
    return 0.5 * (k + k.T)


def principal_ratios(
    k_realised: np.ndarray, k_commanded: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Along each principal axis v_i of the commanded K (ascending): the realised stiffness
    ``v_iᵀ K_realised v_i`` over the commanded ``λ_i``; with the axes (3, 3), columns."""
    lam, v = np.linalg.eigh(k_commanded)
    realised = np.einsum("ji,jk,ki->i", v, k_realised, v)
    return realised / lam, v
