"""Marker, perturbation and haptic force feedback (paper eqs. 1 and 6-9).

The haptic device's deviation ``d`` from its zero position (device frame, m) moves the
virtual marker: ``x_m = x + s R d`` with ``R`` the device-to-base rotation and ``s`` the
scale, so the perturbation is ``p = x - x_m = -s R d`` (eq. 1).

The operator feels the commanded stiffness scaled into the device's range (eqs. 6-8),
``K_s = Q diag(k_s) Q^T`` with
``k_s,i = K_hd,min + (K_hd,max - K_hd,min)(gamma_i - K_min)/(K_max - K_min)``. Because
``k_s`` is affine in ``gamma`` and ``Q Q^T = I``, this equals
``K_hd,min I + c (K - K_min I)`` with ``c = (K_hd,max - K_hd,min)/(K_max - K_min)``: no
second eigen-decomposition is needed. The force is restoring (the printed eq. 9 drops
the sign; the text says it pulls back to zero), ``f = -R^T K_s R d`` in the device frame,
and its magnitude is always clamped to the device's force limit.
"""

from __future__ import annotations

import numpy as np

from wiggle.params import DeviceParams, HapticParams, MethodParams


def perturbation_from_device(device: np.ndarray, params: DeviceParams) -> np.ndarray:
    """p = -s R d: (N, 3) device deviations (device frame, m) -> (N, 3) perturbations (base, m)."""
    return -params.scale * (np.asarray(device, dtype=np.float64) @ params.rotation.T)


def marker_from_device(ee: np.ndarray, device: np.ndarray, params: DeviceParams) -> np.ndarray:
    """x_m = x + s R d: (N, 3) end-effector positions and device deviations -> (N, 3) markers (base, m)."""
    return np.asarray(ee, dtype=np.float64) - perturbation_from_device(device, params)


def haptic_stiffness(
    stiffness: np.ndarray, method: MethodParams, haptic: HapticParams
) -> np.ndarray:
    """K_s (eqs. 6-8): (..., 3, 3) robot stiffness K in N/m -> device stiffness in N/m, base frame."""
    c = (haptic.k_hd_max - haptic.k_hd_min) / (method.k_max_n_per_m - method.k_min_n_per_m)
    out = c * np.asarray(stiffness, dtype=np.float64)
    diag = haptic.k_hd_min - c * method.k_min_n_per_m
    out[..., 0, 0] += diag
    out[..., 1, 1] += diag
    out[..., 2, 2] += diag
    return out


def restoring_force(
    k_s: np.ndarray, device: np.ndarray, rotation: np.ndarray, force_limit_n: float
) -> np.ndarray:
    """f_hd = -R^T K_s R d (eq. 9, restoring), magnitude clamped to ``force_limit_n``.

    Parameters
    ----------
    k_s : (..., 3, 3) device stiffness in N/m, base frame.
    device : (..., 3) device deviation d in m, device frame.
    rotation : (3, 3) R, device-to-base rotation.
    force_limit_n : the largest force magnitude the device may be sent, N.

    Returns
    -------
    (..., 3) force in N, device frame.
    """
    d_base = np.asarray(device, dtype=np.float64) @ rotation.T
    f_base = -np.einsum("...ij,...j->...i", k_s, d_base)
    f = f_base @ rotation
    norm = np.linalg.norm(f, axis=-1, keepdims=True)
    scale = np.where(norm > force_limit_n, force_limit_n / np.maximum(norm, 1e-300), 1.0)
    return f * scale
