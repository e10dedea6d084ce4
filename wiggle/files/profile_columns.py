"""A profile's derived columns from its covariance or from its stiffness: one rule for every
operation that makes profile rows (compose, edit, refine).

Both functions return the columns :class:`~wiggle.files.profile.ProfileWriter` takes besides
``t``, ``position`` and ``orientation``: ``stiffness (N, 3, 3)`` N/m, ``axes (N, 3)`` m
(descending), ``rotation (N, 4)`` quaternion (x, y, z, w) of the principal frame (columns in
the order of ``axes``, det +1), ``valid (N,)``, ``haptic_stiffness (N, 3, 3)`` N/m and
``covariance (N, 3, 3)`` m^2. Matrices row-major, base frame.
"""

from __future__ import annotations

import numpy as np

from wiggle.files.profile import Profile
from wiggle.method.blend import interpolate
from wiggle.method.covariance import to_components
from wiggle.method.haptics import haptic_stiffness
from wiggle.method.rotations import quaternion_from_matrix
from wiggle.method.stiffness import principal_from_stiffness, stiffness_from_covariance
from wiggle.params import MethodParams, Params


def columns_from_covariance(
    covariance: np.ndarray, valid: np.ndarray, params: Params
) -> dict[str, np.ndarray]:
    """Eqs. 3-5 (and 6-8 for the haptic stiffness) on window covariances.

    Parameters
    ----------
    covariance : (N, 3, 3) window covariances Sigma in m^2.
    valid : (N,) rows that have a window; the others get ``K = K_max I`` (warm-up) and a
        zero covariance.
    params : the method's and the haptic parameters.
    """
    valid = np.asarray(valid, dtype=bool)
    c6 = to_components(np.asarray(covariance, dtype=np.float64)).copy()
    c6[~valid] = np.nan  # the kernel's mark of "no window"
    batch = stiffness_from_covariance(c6, params.method)
    return {
        "stiffness": batch.stiffness,
        "axes": batch.axes,
        "rotation": batch.rotation,
        "valid": batch.valid,
        "haptic_stiffness": haptic_stiffness(batch.stiffness, params.method, params.haptic),
        "covariance": batch.covariance,
    }


#: Before their logarithm is taken, covariances are floored at this share of sigma_min (as a
#: standard deviation): a direction nobody wiggled has variance 0, which log-Euclidean
#: operations cannot take; anything below sigma_min maps to K_max by eq. 5 anyway.
COVARIANCE_FLOOR_SHARE = 1e-3


def loggable_covariance(covariance: np.ndarray, method: MethodParams) -> np.ndarray:
    """(N, 3, 3) window covariances (m^2) with every eigenvalue at least
    ``(COVARIANCE_FLOOR_SHARE sigma_min)^2``: symmetric positive definite, the measured
    variances kept wherever they are above that floor."""
    c = np.asarray(covariance, dtype=np.float64)
    lam, v = np.linalg.eigh(0.5 * (c + np.swapaxes(c, -1, -2)))
    lam = np.maximum(lam, (COVARIANCE_FLOOR_SHARE * method.sigma_min_m) ** 2)
    return (v * lam[..., None, :]) @ np.swapaxes(v, -1, -2)


def columns_from_stiffness(
    stiffness: np.ndarray, valid: np.ndarray, params: Params
) -> dict[str, np.ndarray]:
    """The columns of rows whose ``K`` was made directly (a blend, a smoothing).

    The covariance stored for such a row is the one eq. 5 maps to ``K`` with the least
    wiggle: ``Q diag(c^2) Q^T``, the compliance semi-axes ``c = gamma^-1(gamma)`` squared
    (a K of eigenvalues inside ``[K_min, K_max]`` has exactly one such covariance within
    ``[sigma_min^2, sigma_max^2]``). So ``columns_from_covariance`` of it gives ``K`` back.

    Parameters
    ----------
    stiffness : (N, 3, 3) symmetric positive definite K in N/m.
    valid : (N,) validity, carried as it is.
    params : the method's and the haptic parameters.
    """
    k = np.asarray(stiffness, dtype=np.float64)
    k = 0.5 * (k + np.swapaxes(k, -1, -2))
    _gains, frame, axes = principal_from_stiffness(k, params.method)
    covariance = (frame * (axes**2)[..., None, :]) @ np.swapaxes(frame, -1, -2)
    return {
        "stiffness": k,
        "axes": axes,
        "rotation": quaternion_from_matrix(frame),
        "valid": np.asarray(valid, dtype=bool),
        "haptic_stiffness": haptic_stiffness(k, params.method, params.haptic),
        "covariance": covariance,
    }


def columns_at(profile: Profile, t: np.ndarray, params: Params) -> dict[str, np.ndarray]:
    """A profile's columns at other times ``t`` (s): its own rows where a time is one of its
    row times, exactly; between rows ``K`` log-Euclidean interpolated
    (:func:`wiggle.method.blend.interpolate`) and the rest derived from it, but the measured
    covariance, interpolated the same way (:func:`loggable_covariance`); held beyond the ends.
    Validity: both neighbouring rows valid.

    The one rule for reading a profile at another time grid (``edit --splice``, a prior).
    """
    t = np.asarray(t, dtype=np.float64)
    k = interpolate(profile.t, profile.stiffness, t)
    frac = np.interp(t, profile.t, np.arange(len(profile), dtype=np.float64))
    lo = np.floor(frac).astype(np.int64)
    hi = np.minimum(lo + 1, len(profile) - 1)
    valid = profile.valid[lo] & (profile.valid[hi] | (frac == lo))
    columns = columns_from_stiffness(k, valid, params)
    if profile.covariance is not None:
        # The measured covariance travels as what it is (interpolated like K), not the one
        # derived from K (which puts sigma_min^2 where K saturates: compose would soften
        # directions nobody wiggled).
        columns["covariance"] = interpolate(
            profile.t, loggable_covariance(profile.covariance, params.method), t
        )
    row = np.searchsorted(profile.t, t)
    row = np.minimum(row, len(profile) - 1)
    exact = profile.t[row] == t
    if exact.any():
        for name in ("stiffness", "axes", "rotation", "valid", "haptic_stiffness", "covariance"):
            own = getattr(profile, name)
            if own is not None:
                columns[name][exact] = own[row[exact]]
    return columns
