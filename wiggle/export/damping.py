"""Damping for a stiffness profile: critical (or ζ-scaled) damping of the mass-spring-damper
``M ẍ + D ẋ + K x = 0`` the impedance controller renders.

Two models, both with damping ratio ζ (``--damping-ratio``, default 1 = critical):

* scalar mass ``m`` (kg, default 1 kg)::

      D = 2 ζ sqrt(m) K^(1/2)                      (matrix square root, via eigh)

  1 kg is libfranka's ``cartesian_impedance_control`` example (``D = 2 sqrt(K)``) and the
  unit mass of the Kronander & Billard stability condition.

* 3x3 inertia ``M`` (kg, SPD), double diagonalisation (Albu-Schäffer et al., 2003). The
  generalised eigenproblem ``K v = λ M v`` (``scipy.linalg.eigh(K, M)``) gives ``V`` with
  ``Vᵀ M V = I`` and ``Vᵀ K V = Λ``. With ``Q = V⁻¹`` (so ``M = Qᵀ Q``, ``K = Qᵀ Λ Q``)::

      D = Qᵀ diag(2 ζ sqrt(λ_i)) Q

  In modal coordinates ``z = Q x`` the dynamics decouple into
  ``z̈_i + 2 ζ sqrt(λ_i) ż_i + λ_i z_i = 0``: every mode has natural frequency ``sqrt(λ_i)``
  and damping ratio exactly ζ. Computed batched without an inverse: with the Cholesky factor
  ``M = L Lᵀ``, ``K̂ = L⁻¹ K L⁻ᵀ = U Λ Uᵀ``, ``V = L⁻ᵀ U`` and ``Q = Uᵀ Lᵀ``, hence
  ``D = 2 ζ L K̂^(1/2) Lᵀ``. For ``M = m I`` this is the scalar formula.

* the arm's own inertia along the trajectory (``export --robot``): ``M(t) = Λ(q(t))``, the
  translational operational-space inertia of the robot model at the joint positions that put
  the tool on each sample (:mod:`wiggle.robot`), sample by sample in the same double
  diagonalisation.

* the full 6x6 (``export --robot`` beside the 3x3 above, for controllers that take a full
  D₆): the same double diagonalisation in six dimensions (Albu-Schäffer et al. 2003 state it
  so), on the operational-space inertia ``Λ₆(q(t)) = (J M_q⁻¹ Jᵀ)⁻¹`` and
  ``K₆ = diag(K, k_rot/2 I)``. Why a full D₆: at the tool, translation and rotation share
  inertia (Λ₆'s off-diagonal block), so a push along an axis also turns the tool, and with
  a block-diagonal ``diag(D, d_rot I)`` the coupled modes keep ζ 0.6-0.8 on the Panda
  (``wiggle simulate`` measures them, :mod:`wiggle.robot.modes`); D₆ makes every mode of
  the task ζ. Why ``k_rot/2``: the controllers' orientation error is the vector part of the
  error quaternion, ``sin(θ/2) n ≈ θ/2 n``, so the rotational spring they render for small
  angles is ``k_rot/2`` (:mod:`wiggle.robot.controller`).

Rotational damping beside a 3x3 D (the 6x6 matrices of the bag layouts): the same model with
unit rotational inertia, ``d_rot = 2 ζ sqrt(k_rot)`` N·m·s/rad on each rotational axis.

Shapes: stiffness ``(N, 3, 3)`` N/m in, damping ``(N, 3, 3)`` N·s/m out (``(N, 6, 6)``,
translation first: N·s/m, N·s/rad, N·m·s/m, N·m·s/rad, for the full D₆); matrices row-major.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from wiggle.method.spd import congruence, sqrtm_spd, symmetrise

#: The default scalar mass, kg.
DEFAULT_MASS_KG = 1.0


@dataclass(frozen=True)
class DampingModel:
    """How damping follows stiffness.

    Attributes
    ----------
    damping_ratio : ζ > 0 (1 = critical).
    mass_kg : scalar mass m, kg (used when ``inertia_kg`` is None).
    inertia_kg : 3x3 SPD inertia M as nested tuples (row-major), kg; None for a scalar mass.
    inertia_source : the file the inertia was read from (for the sidecar).
    inertia_series : (N, 3, 3) SPD inertia per sample, kg, when it changes along the
        trajectory (``export --robot``); then every batch given to :meth:`damping` and
        :meth:`unit_mass` is the N samples (or :meth:`at` picks some).
    operational_series : (N, 6, 6) SPD operational-space inertia Λ₆ per sample (kg, kg·m,
        kg·m²; translation first), with ``inertia_series`` (``export --robot``): the full
        D₆ of :meth:`damping_6x6`.
    """

    damping_ratio: float = 1.0
    mass_kg: float = DEFAULT_MASS_KG
    inertia_kg: tuple[tuple[float, float, float], ...] | None = None
    inertia_source: str | None = None
    inertia_series: np.ndarray | None = field(default=None, compare=False, repr=False)
    operational_series: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def inertia(self) -> np.ndarray:
        """M as a (3, 3) array (``m I`` for a scalar mass; a series' mean)."""
        if self.inertia_series is not None:
            return self.inertia_series.mean(axis=0)
        if self.inertia_kg is None:
            return self.mass_kg * np.eye(3)
        return np.array(self.inertia_kg, dtype=float)

    @property
    def cholesky(self) -> np.ndarray:
        """L, lower triangular with ``M = L Lᵀ`` ((N, 3, 3) for a series)."""
        if self.inertia_series is not None:
            return np.linalg.cholesky(self.inertia_series)
        return np.linalg.cholesky(self.inertia)

    def at(self, index: np.ndarray | list[int] | slice) -> DampingModel:
        """The model for some samples only (a series is cut to them; others are unchanged)."""
        if self.inertia_series is None:
            return self
        six = self.operational_series
        return replace(
            self,
            inertia_series=self.inertia_series[index],
            operational_series=None if six is None else six[index],
        )

    def damping(self, stiffness: np.ndarray) -> np.ndarray:
        """D for each K: ``(N, 3, 3)`` N/m -> ``(N, 3, 3)`` N·s/m."""
        if self.inertia_series is not None:
            return damping_double_diagonalisation(
                stiffness, self.inertia_series, self.damping_ratio
            )
        if self.inertia_kg is None:
            return damping_scalar_mass(stiffness, self.damping_ratio, self.mass_kg)
        return damping_double_diagonalisation(stiffness, self.inertia, self.damping_ratio)

    def damping_6x6(self, stiffness: np.ndarray, k_rot: float) -> np.ndarray | None:
        """The full D₆ (N, 6, 6) for each K (N, 3, 3) N/m with the rotational stiffness
        ``k_rot`` N·m/rad, or None without an operational-space inertia series."""
        if self.operational_series is None:
            return None
        return damping_6x6(stiffness, k_rot, self.operational_series, self.damping_ratio)

    def unit_mass(self, a: np.ndarray) -> np.ndarray:
        """``L⁻¹ A L⁻ᵀ``: a stiffness or damping in the coordinates ``y = Lᵀ x`` where the
        inertia is the identity (what the unit-mass stability condition is stated for)."""
        w = np.linalg.inv(self.cholesky)
        if w.ndim == 3:
            return symmetrise(w @ a @ np.swapaxes(w, 1, 2))
        return congruence(w, a)

    def rotational_damping(self, k_rot: float) -> float:
        """``2 ζ sqrt(k_rot · 1 kg·m²)``, N·m·s/rad (unit rotational inertia)."""
        return 2.0 * self.damping_ratio * math.sqrt(k_rot)

    def describe(self) -> dict[str, object]:
        """Plain data for the sidecar."""
        if self.inertia_series is not None:
            eig = np.linalg.eigvalsh(self.inertia_series)
            out: dict[str, object] = {
                "model": "double diagonalisation with the robot's inertia along the trajectory",
                "formula": "K v = lambda M(t) v, M(t) = Lambda(q(t)) = (J_v M_q^-1 J_v^T)^-1",
                "damping_ratio": self.damping_ratio,
                "inertia_source": self.inertia_source,
                "inertia_mean_kg": [list(r) for r in self.inertia.tolist()],
                "inertia_eigenvalue_range_kg": [float(eig.min()), float(eig.max())],
            }
            if self.operational_series is not None:
                out["damping_6x6"] = {
                    "model": "6-D double diagonalisation with the operational-space inertia",
                    "formula": "K6 v = lambda Lambda6(t) v, K6 = diag(K, k_rot/2 I), "
                    "Lambda6(t) = (J M_q^-1 J^T)^-1, D6 = Q^T diag(2 zeta sqrt(lambda)) Q",
                    "why_k_rot_half": "the orientation error is the error quaternion's vector "
                    "part, sin(theta/2) n: the rendered rotational stiffness is k_rot/2",
                    "order": "translation first; row-major",
                }
            return out
        if self.inertia_kg is None:
            return {
                "model": "scalar mass",
                "formula": "D = 2 zeta sqrt(m) K^(1/2) (matrix square root)",
                "damping_ratio": self.damping_ratio,
                "mass_kg": self.mass_kg,
            }
        return {
            "model": "double diagonalisation (Albu-Schaeffer et al. 2003)",
            "formula": "K v = lambda M v, V^T M V = I, Q = V^-1, D = Q^T diag(2 zeta sqrt(lambda)) Q",
            "damping_ratio": self.damping_ratio,
            "inertia_kg": [list(r) for r in self.inertia_kg],
            "inertia_source": self.inertia_source,
        }


def damping_scalar_mass(stiffness: np.ndarray, zeta: float, mass_kg: float) -> np.ndarray:
    """``D = 2 ζ sqrt(m) K^(1/2)``; ``(..., 3, 3)`` N/m -> N·s/m."""
    return 2.0 * zeta * math.sqrt(mass_kg) * sqrtm_spd(stiffness)


def translational_inertia(operational: np.ndarray) -> np.ndarray:
    """Λ (…, 3, 3) kg from Λ₆ (…, 6, 6): ``((Λ₆⁻¹)_tt)⁻¹ = (J_v M_q⁻¹ J_vᵀ)⁻¹``, the inertia
    a force at the tool meets with the orientation free to turn."""
    lam = np.linalg.inv(np.linalg.inv(operational)[..., :3, :3])
    return symmetrise(lam)


def damping_6x6(
    stiffness: np.ndarray, k_rot: float, operational: np.ndarray, zeta: float
) -> np.ndarray:
    """The full D₆ (N, 6, 6): ``K₆ = diag(K, k_rot/2 I)`` double-diagonalised with Λ₆.

    Parameters
    ----------
    stiffness : (N, 3, 3) SPD K, N/m.
    k_rot : the controller's rotational stiffness, N·m/rad (renders ``k_rot/2`` for small
        angles: module docstring).
    operational : (N, 6, 6) SPD Λ₆, translation first.
    zeta : damping ratio.
    """
    stiffness = np.asarray(stiffness, dtype=float)
    k6 = np.zeros((len(stiffness), 6, 6))
    k6[:, :3, :3] = stiffness
    k6[:, 3:, 3:] = 0.5 * k_rot * np.eye(3)
    chol = np.linalg.cholesky(operational)
    w = np.linalg.inv(chol)
    k_hat = symmetrise(w @ k6 @ np.swapaxes(w, 1, 2))
    return symmetrise(2.0 * zeta * (chol @ sqrtm_spd(k_hat) @ np.swapaxes(chol, 1, 2)))


def damping_double_diagonalisation(
    stiffness: np.ndarray, inertia: np.ndarray, zeta: float
) -> np.ndarray:
    """``D = Qᵀ diag(2 ζ sqrt(λ)) Q`` for ``K v = λ M v`` (module docstring), batched.

    Parameters
    ----------
    stiffness : (..., 3, 3) SPD, N/m.
    inertia : (3, 3) SPD, kg; or (N, 3, 3), one per sample of an (N, 3, 3) stiffness.
    zeta : damping ratio.
    """
    chol = np.linalg.cholesky(inertia)
    w = np.linalg.inv(chol)
    if chol.ndim == 3:
        k_hat = symmetrise(w @ stiffness @ np.swapaxes(w, 1, 2))
        return symmetrise(2.0 * zeta * (chol @ sqrtm_spd(k_hat) @ np.swapaxes(chol, 1, 2)))
    k_hat = congruence(w, stiffness)  # L⁻¹ K L⁻ᵀ
    return symmetrise(2.0 * zeta * (chol @ sqrtm_spd(k_hat) @ chol.T))


def least_damped_ratio(
    stiffness: np.ndarray, damping: np.ndarray, inertia: np.ndarray
) -> np.ndarray:
    """The damping ratio of the least-damped mode of ``Λ ẍ + D ẋ + K x = 0``, (N,).

    From the exact poles ``s`` of the state matrix ``[[0, I], [-Λ⁻¹K, -Λ⁻¹D]]`` (numpy's
    ``eigvals``, stacked): ``ζ = -Re(s) / |s|``, the smallest over the poles (real poles,
    an overdamped mode, count as 1). Exact for any D, coupled or not.

    Parameters
    ----------
    stiffness, damping : (N, 3, 3) K N/m and D N·s/m (base frame).
    inertia : (N, 3, 3) Λ kg, the translational operational-space inertia.
    """
    k = np.asarray(stiffness, dtype=float)
    d = np.asarray(damping, dtype=float)
    inv = np.linalg.inv(np.asarray(inertia, dtype=float))
    n = len(k)
    a = np.zeros((n, 6, 6))
    a[:, :3, 3:] = np.eye(3)
    a[:, 3:, :3] = -inv @ k
    a[:, 3:, 3:] = -inv @ d
    poles = np.linalg.eigvals(a)
    zeta = -poles.real / np.maximum(np.abs(poles), 1e-300)
    return np.minimum(zeta, 1.0).min(axis=1)
