"""The approach: from where the arm stands to the profile's first pose, gently.

A controller starts holding the pose the arm is at; a bag whose first pose is elsewhere
moves the target there at once (the demo's export from Franka's ready pose: 0.17 m, about
40 N commanded and 0.4 m/s at the tool). ``export --from`` prepends a segment that takes the
equilibrium from the start pose to the first pose along a straight line (orientation by
slerp) with a minimum-jerk time law, ``s(u) = 10 u³ - 15 u⁴ + 6 u⁵``, whose peak speed is
``1.875 L / T`` and peak acceleration ``5.7735 L / T²`` (at ``u = 1/2`` and
``u = (3 - √3) / 6``).

Its duration T is the shortest for which, along the way,

- the tool's speed stays within ``max_speed`` (0.25 m/s) and its turning rate within
  ``max_turn_rate`` (0.5 rad/s);
- the force the spring commands to drag the arm along stays within ``max_force`` (20 N):
  following a moving equilibrium, a damper D on the tool's velocity and a mass m take
  ``K e = D v + m a`` (its steady part ``D v``: the spring must pull the damper along; the
  controllers' pose filters only delay it). Bounded by ``d_max v_peak + m_max a_peak`` with
  the largest eigenvalues of the damping and the inertia the export states.

The stiffness during the approach is what the controller holds when it starts, where its
source states it (Mayr's 200 N/m), else the profile's first K. Shapes: positions (3,) m,
quaternions (4,) x, y, z, w, base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Speed limit of the tool during the approach, m/s (DESIGN 6: 0.25 m/s on a Panda).
MAX_SPEED_M_PER_S = 0.25
#: Turning-rate limit of the tool during the approach, rad/s.
MAX_TURN_RATE_RAD_PER_S = 0.5
#: Force limit of the spring during the approach, N (DESIGN 6: 20 N).
MAX_FORCE_N = 20.0
#: Peak speed and acceleration of the minimum-jerk law per unit distance and duration.
PEAK_SPEED = 1.875
PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class ApproachStart:
    """Where the arm stands when the controller starts.

    Attributes
    ----------
    position : (3,) m, the tool point, base frame.
    orientation : (4,) its orientation, quaternion (x, y, z, w), base frame.
    description : how it was given (``"ready: Franka's ready pose, joints [...] rad"``).
    """

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    description: str


@dataclass(frozen=True)
class Approach:
    """The approach segment as planned.

    Attributes
    ----------
    duration_s : T, s; distance_m : L, m; angle_rad : the turn, rad.
    peak_speed_m_per_s, peak_turn_rate_rad_per_s, peak_acceleration_m_per_s2 : the law's.
    force_bound_n : ``d_max v_peak + m_max a_peak``, N.
    stiffness_n_per_m : (3, 3) K held during it.
    """

    duration_s: float
    distance_m: float
    angle_rad: float
    peak_speed_m_per_s: float
    peak_turn_rate_rad_per_s: float
    peak_acceleration_m_per_s2: float
    force_bound_n: float
    stiffness_n_per_m: np.ndarray


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """``s(u) = 10 u³ - 15 u⁴ + 6 u⁵`` for u in [0, 1]."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def plan(
    start: ApproachStart,
    position: np.ndarray,
    orientation: np.ndarray,
    damping_max_n_s_per_m: float,
    mass_max_kg: float,
    stiffness: np.ndarray,
    max_speed: float = MAX_SPEED_M_PER_S,
    max_turn_rate: float = MAX_TURN_RATE_RAD_PER_S,
    max_force: float = MAX_FORCE_N,
) -> Approach:
    """The shortest approach from ``start`` to ``position`` (3,), ``orientation`` (4,) within
    the limits (module docstring)."""
    from scipy.spatial.transform import Rotation

    p0 = np.asarray(start.position, dtype=float)
    distance = float(np.linalg.norm(np.asarray(position, dtype=float) - p0))
    r0 = Rotation.from_quat(start.orientation)
    angle = float((Rotation.from_quat(orientation) * r0.inv()).magnitude())
    # speed and turning rate: T >= 1.875 L / v_max, 1.875 angle / w_max
    t_min = max(PEAK_SPEED * distance / max_speed, PEAK_SPEED * angle / max_turn_rate, 0.5)
    # force: d 1.875 L / T + m 5.77 L / T² <= F, the positive root of F T² - b T - c = 0
    b = damping_max_n_s_per_m * PEAK_SPEED * distance
    c = mass_max_kg * PEAK_ACCELERATION * distance
    t_force = (b + math.sqrt(b * b + 4.0 * max_force * c)) / (2.0 * max_force)
    duration = max(t_min, t_force)
    v = PEAK_SPEED * distance / duration
    a = PEAK_ACCELERATION * distance / duration**2
    return Approach(
        duration_s=duration,
        distance_m=distance,
        angle_rad=angle,
        peak_speed_m_per_s=v,
        peak_turn_rate_rad_per_s=PEAK_SPEED * angle / duration,
        peak_acceleration_m_per_s2=a,
        force_bound_n=damping_max_n_s_per_m * v + mass_max_kg * a,
        stiffness_n_per_m=np.asarray(stiffness, dtype=float),
    )


def poses(
    start: ApproachStart, position: np.ndarray, orientation: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (M, 3) m and orientations (M, 4) along the approach at shares of its time
    ``u`` (M,) in [0, 1): the minimum-jerk law on the line and the slerp, sign-continuous
    with the profile's first orientation."""
    from scipy.spatial.transform import Rotation, Slerp

    s = minimum_jerk(u)
    p0 = np.asarray(start.position, dtype=float)
    pos = p0 + s[:, None] * (np.asarray(position, dtype=float) - p0)
    ends = Rotation.from_quat(np.vstack([start.orientation, orientation]))
    quat = Slerp([0.0, 1.0], ends)(s).as_quat()
    # the hemisphere of the profile's first orientation (the export keeps it continuous)
    quat *= np.where(quat @ np.asarray(orientation, dtype=float) < 0.0, -1.0, 1.0)[:, None]
    return pos, quat


def reach_before_force_n(stiffness: np.ndarray, max_force: float = MAX_FORCE_N) -> float:
    """How far, m, the arm may stand from the first pose before the first message commands
    more than ``max_force`` N through the stiffness (3, 3) N/m it carries: ``F / λ_max(K)``."""
    return max_force / float(np.linalg.eigvalsh(np.asarray(stiffness, dtype=float)).max())
