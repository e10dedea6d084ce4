"""The arm executing a command stream, tick by tick, with optional pushes at the tool.

The controller receives command samples (pose, K, D) at their own rate and holds each until
the next, as a ROS controller holds the last message; a controller with a command filter
moves its executed values a share ``filter_step`` of the way each tick (franka's example,
Mayr's ``filtering``). Each tick: ``mj_step1`` (kinematics and bias forces of the current
state), the law (:class:`~wiggle.robot.controller.CartesianImpedance`), the push force
applied at the tool point, ``mj_step2``.

What is kept: the state every ``record_every`` ticks (a trace for the result file) and the
tool position at every tick inside the requested windows (the probes' responses), so
memory grows with the number of probes, not with the profile's length beyond the trace.

Conventions: SI units; quaternions (x, y, z, w) in :class:`Commands` (wiggle's files),
(w, x, y, z) only where MuJoCo takes them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from wiggle.robot.controller import CartesianImpedance, Gains, stacked
from wiggle.robot.model import Arm


@dataclass(frozen=True)
class Commands:
    """What the controller receives.

    Attributes
    ----------
    t : (N,) s, increasing, evenly spaced at ``rate_hz``.
    position : (N, 3) m, the equilibrium positions.
    orientation : (N, 4) (x, y, z, w), the equilibrium orientations.
    stiffness : (N, 3, 3) N/m.
    damping : (N, 3, 3) N s/m.
    rate_hz : the command rate, Hz.
    filter_step : the controller's per-tick filter share in (0, 1] (1: no filter).
    initial_kd : (3, 6) ``[K | D]`` the controller holds when it starts, which its filter
        moves from (None: the first command, as if it held it already).
    damping6 : (N, 6, 6) the full D₆ (row-major, translation first; N s/m, N s/rad,
        N m s/m, N m s/rad) when the command carries one: it replaces ``diag(damping, d_rot
        I)`` (``damping`` is then the export's 3x3 for other controllers, not executed).
    """

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    rate_hz: float
    filter_step: float = 1.0
    initial_kd: np.ndarray | None = None
    damping6: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def executed_damping(self) -> np.ndarray:
        """What the controller executes: ``damping6`` (N, 6, 6) when given, else ``damping``
        (N, 3, 3) beside its fixed rotational block (:func:`~wiggle.robot.controller.stacked`)."""
        return self.damping if self.damping6 is None else self.damping6

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) + 1.0 / self.rate_hz

    def frozen_at(self, i: int) -> Commands:
        """Sample ``i`` alone: K, D and the pose held for ever."""
        s = slice(i, i + 1)
        return Commands(
            self.t[s] - self.t[i],
            self.position[s],
            self.orientation[s],
            self.stiffness[s],
            self.damping[s],
            self.rate_hz,
            1.0,
            damping6=None if self.damping6 is None else self.damping6[s],
        )


@dataclass(frozen=True)
class Push:
    """A force ``force_n`` (3,) N at the tool point from ``start_s`` for ``duration_s``
    (times from the run's start)."""

    start_s: float
    duration_s: float
    force_n: np.ndarray


@dataclass
class Trace:
    """The run, every ``record_every`` ticks: time (s), tool position (m), commanded position
    (m), joint positions (rad) and torques (N m)."""

    t: list[float] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)
    commanded: list[np.ndarray] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    tau: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t": np.array(self.t),
            "position": np.array(self.position).reshape(-1, 3),
            "commanded": np.array(self.commanded).reshape(-1, 3),
            "q": np.array(self.q).reshape(-1, 7),
            "tau": np.array(self.tau).reshape(-1, 7),
        }


@dataclass(frozen=True)
class RunResult:
    """A run: its trace, the tool positions (M_w, 3) in each window, the largest torque
    share of the limit per joint (7,) and the smallest joint-limit margin per joint (7,) rad
    (both over the trace's samples)."""

    trace: dict[str, np.ndarray]
    windows: list[np.ndarray]
    torque_share: np.ndarray
    limit_margin_rad: np.ndarray


def wxyz(xyzw: np.ndarray) -> np.ndarray:
    """(…, 4) quaternions (x, y, z, w) -> (w, x, y, z)."""
    return np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)


def execute(
    arm: Arm,
    commands: Commands,
    q0: np.ndarray,
    duration_s: float,
    gains: Gains = Gains(),  # noqa: B008 - frozen dataclass, never mutated
    pushes: tuple[Push, ...] = (),
    windows: tuple[tuple[float, float], ...] = (),
    record_every: int = 10,
) -> RunResult:
    """Run the arm from rest at ``q0`` (7,) rad for ``duration_s`` s of simulated time.

    Parameters
    ----------
    windows : (start, stop) times (s from the start) in which the tool position is kept at
        every tick.
    record_every : ticks between two trace samples.
    """
    import mujoco

    m, d = arm.model, arm.data
    mujoco.mj_resetData(m, d)
    d.qpos[arm.qpos] = q0
    mujoco.mj_forward(m, d)
    controller = CartesianImpedance(arm, gains, q0)
    dt = arm.timestep_s
    ticks = round(duration_s / dt)
    quat = wxyz(np.asarray(commands.orientation, dtype=float))
    d_rot = gains.rotational_damping
    kd = stacked(commands.stiffness, commands.executed_damping, d_rot)
    position = np.ascontiguousarray(commands.position, dtype=float)
    n, rate, a = len(commands), commands.rate_hz, commands.filter_step
    # The executed values start where the controller starts (its own state, else the first
    # command), and its filter moves them from there.
    initial = commands.initial_kd
    kd_run = kd[0].copy() if initial is None else stacked(initial[:, :3], initial[:, 3:], d_rot)
    x_run, q_run = position[0].copy(), quat[0].copy()
    site, site_body = arm.site, int(m.site_bodyid[arm.site])
    # Pushes and windows as tick events, walked with a pointer each (they may overlap
    # nothing: pushes are sorted, as are windows), so a tick costs the same however many.
    pushes_t = sorted(
        (
            round(p.start_s / dt),
            round((p.start_s + p.duration_s) / dt),
            np.asarray(p.force_n, float),
        )
        for p in pushes
    )
    windows_t = sorted((round(a0 / dt), round(b0 / dt), w) for w, (a0, b0) in enumerate(windows))
    kept: list[np.ndarray] = [np.empty((0, 3))] * len(windows)
    for a0, b0, w in windows_t:
        kept[w] = np.full((max(0, b0 - a0), 3), np.nan)
    for events, what in ((pushes_t, "pushes"), (windows_t, "windows")):
        if any(b[0] < a_[1] for a_, b in itertools.pairwise(events)):
            raise ValueError(f"{what} overlap")
    next_push = next_window = 0
    push_on: tuple[int, int, np.ndarray] | None = None
    window_on: tuple[int, int, int] | None = None
    qfrc_push = np.zeros(m.nv)
    zero3 = np.zeros(3)
    trace = Trace()
    tau_peak = np.zeros(7)
    q_lo, q_hi = np.full(7, np.inf), np.full(7, np.inf)
    dofs, qadr, q_min, q_max = arm.dofs, arm.qpos, arm.limits.q_min, arm.limits.q_max
    # The applied-force slots of the arm's dofs: a view when they are the model's first
    # seven (no index array per tick).
    start = int(dofs[0])
    contiguous = bool(np.array_equal(dofs, np.arange(start, start + 7)))
    applied = d.qfrc_applied[start : start + 7] if contiguous else None
    i = 0
    next_command = (i + 1) / rate  # when the next command sample arrives, s
    kd_cmd, x_cmd, q_cmd = kd[0], position[0], quat[0]
    for k in range(ticks):
        t = k * dt
        while i + 1 < n and t + 1e-9 >= next_command:
            i += 1
            next_command = (i + 1) / rate
        if a >= 1.0:
            kd_cmd, x_cmd, q_cmd = kd[i], position[i], quat[i]
        else:
            kd_run += a * (kd[i] - kd_run)
            x_run += a * (position[i] - x_run)
            target = quat[i] if float(quat[i] @ q_run) >= 0.0 else -quat[i]
            q_run += a * (target - q_run)
            q_run /= np.linalg.norm(q_run)
            kd_cmd, x_cmd, q_cmd = kd_run, x_run, q_run
        mujoco.mj_step1(m, d)
        tau = controller.torque(x_cmd, q_cmd, kd_cmd)
        if applied is not None:
            np.copyto(applied, tau)
        else:
            d.qfrc_applied[dofs] = tau
        if push_on is not None and k >= push_on[1]:
            push_on = None
        if push_on is None and next_push < len(pushes_t) and k >= pushes_t[next_push][0]:
            push_on = pushes_t[next_push]
            next_push += 1
        if push_on is not None:
            qfrc_push[:] = 0.0
            mujoco.mj_applyFT(m, d, push_on[2], zero3, d.site_xpos[site], site_body, qfrc_push)
            d.qfrc_applied += qfrc_push
        mujoco.mj_step2(m, d)
        if window_on is not None and k >= window_on[1]:
            window_on = None
        if window_on is None and next_window < len(windows_t) and k >= windows_t[next_window][0]:
            window_on = windows_t[next_window]
            next_window += 1
        if window_on is not None:
            kept[window_on[2]][k - window_on[0]] = d.site_xpos[site]
        if k % record_every == 0:
            q = d.qpos[qadr]
            np.maximum(tau_peak, np.abs(tau), out=tau_peak)
            np.minimum(q_lo, q - q_min, out=q_lo)
            np.minimum(q_hi, q_max - q, out=q_hi)
            trace.t.append((k + 1) * dt)
            trace.position.append(d.site_xpos[site].copy())
            trace.commanded.append(np.array(x_cmd))
            trace.q.append(q.copy())
            trace.tau.append(tau.copy())
    return RunResult(trace.arrays(), kept, tau_peak / arm.limits.torque, np.minimum(q_lo, q_hi))
