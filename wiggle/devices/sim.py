"""The simulated operator (``--source sim``): a seeded person who wiggles the haptic device.

The person sees what a study participant sees (:class:`~wiggle.devices.base.OperatorView`):
the reference ellipsoid (or none, in a free demonstration), the commanded one and the live
accuracies, and moves the device like a person does:

- **Motion.** Along each of the reference's principal directions (the person's *motion
  frame*), a band-limited oscillation: a sum of three sinusoids whose frequencies drift
  slowly (Ornstein-Uhlenbeck) inside 1-3 Hz, normalised to unit variance and scaled to the
  wanted standard deviation; plus signal-dependent motor noise (low-pass filtered, a
  fraction of the amplitude) and a small isotropic tremor. The first two directions share
  their dominant rhythm a quarter period apart (an elliptical stroke, as people wiggle in a
  plane), which keeps their correlation over a 1 s window, and so the tilt of the commanded
  ellipsoid, small; the minor sinusoids and the jitter of the quarter period still tilt it
  by some degrees now and then, as a person's 2-DoF wiggle does. Every update is O(1) per
  sample.
- **Target.** The wanted wiggle standard deviation along reference axis ``i`` is its
  semi-axis ``a_i`` in marker metres (the covariance of ``p = -s R d`` is the marker's), so
  the device deviation is ``d = R^T m / s`` for a marker deviation ``m``. Axes at
  ``sigma_min`` (the "short" axes) are held still: tremor only.
- **Adaptation.** With a perception delay (0.25 s: the person acts on what they saw that
  long ago), a proportional-integral correction of the per-axis log gain on
  ``log(a_i / e_i)``, ``e_i`` the commanded ellipsoid's extent along reference axis ``i``,
  and a rotation of the motion frame that turns the commanded principal directions toward
  the reference's (each reference axis against the commanded axis pointing most nearly the
  same way), never aiming more than ``aim_error_limit_deg`` off the reference. Each trial
  starts with a random gain error and a random misalignment of the motion frame, which the
  correction then shrinks. The person waits ``settle_time_s`` after starting a trial before
  correcting (they know the display lags by a window).
- **Trials.** On a new reference the person keeps doing what they did for a reaction time,
  then turns the motion toward the new reference (slewing frame and amplitudes with a time
  constant, so the hand never jumps). They press button 1 ("done": bit 0 set for
  ``press_duration_s``, one rising edge) once the live size and orientation accuracies have
  both stayed above their thresholds for ``hold_time_s`` with a valid window, or when the
  trial has lasted ``timeout_s``. In a free demonstration (no reference) they wiggle a
  slowly varying random ellipsoid and never press.
- **Skill.** The seed draws the person (:class:`OperatorSkill`): noise and tremor level,
  misalignment, adaptation rates, gain bias, how steady the elliptical stroke is.
- **Button 2.** Held over the ``overwrite_spans`` given (``--source
  sim:overwrite=T0:T1,...``): what an operator refining a prior does to record.
- **Force.** The feedback force pushes the hand slightly: the hand is a spring of
  ``hand_stiffness_n_per_m``, so the device gives way by ``f / k_hand`` (the feedback is
  restoring and at most a few tens of N/m, well below the hand's stiffness: stable).

Determinism: the same seed, the same sequence of ``read`` times and the same views give the
same samples. Per-sample random numbers come from their own generator, drawn in a fixed
amount per sample whatever the person is doing, so two runs that differ only in what they
were shown stay identical until the person reacts to the difference.

The person learns the smallest semi-axis the display can show (``sigma_min``) from the
method parameters when given, else from the commanded ellipsoid itself: during warm-up and
whenever the hand is still it is exactly ``sigma_min`` on every axis.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from wiggle.devices.base import DeviceSample, OperatorView
from wiggle.params import DeviceParams, MethodParams, Params

#: The four frame sign changes that leave an ellipsoid with three distinct axes unchanged (D2).
_D2 = (
    np.array([1.0, 1.0, 1.0]),
    np.array([1.0, -1.0, -1.0]),
    np.array([-1.0, 1.0, -1.0]),
    np.array([-1.0, -1.0, 1.0]),
)

# Layout of the per-sample block of standard normals (fixed size: see the module docstring).
_N_FREQ = 8  # 0, 1: dominant rhythms (directions 0+1, direction 2); 2..7: two minor per direction
_Z_FREQ = slice(0, 8)
_Z_QUAD = 8
_Z_AMP = slice(9, 12)
_Z_NOISE = slice(12, 15)
_Z_TREMOR = slice(15, 18)
_Z_WANDER = slice(18, 21)
_Z_FREE_AXES = slice(21, 24)
_Z_FREE_ROT = slice(24, 27)
_N_NORMALS = 27

#: Pairings of reference axes (position) with commanded axes (value).
_PERMUTATIONS = tuple(np.array(p) for p in itertools.permutations(range(3)))
_RANKS = np.arange(3)

_MAX_CONTROL_STEP_S = 0.05  # a long gap between reads must not kick the integrators
_HISTORY_MAX = 4096  # views kept at most (the loop normally pops them as it reads)


@dataclass(frozen=True)
class OperatorParams:
    """How the simulated person behaves (population values; :class:`OperatorSkill` varies them).

    Attributes
    ----------
    freq_min_hz, freq_max_hz : band of the wiggle frequencies, Hz (default 1-3 Hz).
    freq_drift_std_hz : std. deviation of a frequency around its centre, Hz (0.15).
    freq_drift_time_s : correlation time of the frequency drift, s (2.0).
    component_weights : relative amplitudes of the dominant and the two minor sinusoids of
        each direction (1.0, 0.25, 0.12); normalised to unit variance.
    quadrature_jitter_deg : std. deviation of the phase between the first two directions
        around a quarter period, deg (10; scaled by skill).
    quadrature_time_s : its correlation time, s (3.0).
    amplitude_jitter : std. deviation of the slow log-amplitude wobble (0.08).
    amplitude_jitter_time_s : its correlation time, s (1.0).
    noise_fraction : motor noise std. deviation as a fraction of the wiggle amplitude, along
        each direction (0.06; scaled by skill).
    noise_time_s : low-pass time constant of the motor noise, s (0.05: corner ~3 Hz).
    tremor_std_m : isotropic tremor std. deviation at the device, device metres (0.0008;
        scaled by skill).
    tremor_time_s : low-pass time constant of the tremor, s (0.015: corner ~10 Hz).
    reaction_time_s : time from a new reference appearing to the person acting on it, s (0.5).
    perception_delay_s : age of the view the person acts on, s (0.25).
    settle_time_s : time after starting a trial before the person corrects, s (1.0).
    move_time_s : time constant of the hand turning to new directions and amplitudes, s (0.3).
    size_gain_p : proportional gain on the log size error ``log(a / e)`` (0.2; scaled by skill).
    size_gain_i_per_s : integral gain on it, 1/s (0.5; scaled by skill; with the ~1 s lag of
        delay + window + hand, gains much above 1/s oscillate).
    log_gain_limit : the log gain stays within +-this (1.0: a factor e).
    initial_gain_error : std. deviation of the log gain error at a trial's start (0.25).
    gain_bias_std : std. deviation of a person's persistent log gain bias (0.15).
    misalignment_deg : typical angle of the motion frame's error at a trial's start, deg (12;
        scaled by skill).
    orientation_gain_per_s : rate of the motion frame's correction, 1/s (0.5; scaled by skill).
    aim_error_limit_deg : the person never aims further than this from the reference, deg (30).
    orientation_wander_deg : typical slow wander of the motion frame, deg (2.0).
    orientation_wander_time_s : its correlation time, s (2.0).
    short_axis_tolerance : a reference axis up to ``sigma_min * (1 + this)`` is short (0.05).
    distinct_tolerance : axes within this relative difference look alike to the person, whose
        directions they therefore do not trust (0.25).
    size_threshold_pct, orientation_threshold_pct : live accuracies needed to press, % (90, 90).
    hold_time_s : how long both must hold before the press, s (0.5).
    timeout_s : the person gives up and presses after this long in a trial, s (20).
    press_duration_s : how long button 1 stays down, s (0.1).
    free_axes_log_std : spread of the free demonstration's semi-axes, log (0.5).
    free_axes_time_s : their correlation time, s (4.0).
    free_rotation_deg_per_s : typical turning rate of the free ellipsoid, deg/s (15).
    free_rotation_time_s : correlation time of the turning rate, s (2.0).
    hand_stiffness_n_per_m : the hand's stiffness against the feedback force, N/m (300;
        ``math.inf``: the force is ignored).
    skill_spread : log std. deviation of the per-person multipliers (0.3).
    """

    freq_min_hz: float = 1.0
    freq_max_hz: float = 3.0
    freq_drift_std_hz: float = 0.15
    freq_drift_time_s: float = 2.0
    component_weights: tuple[float, float, float] = (1.0, 0.25, 0.12)
    quadrature_jitter_deg: float = 10.0
    quadrature_time_s: float = 3.0
    amplitude_jitter: float = 0.08
    amplitude_jitter_time_s: float = 1.0
    noise_fraction: float = 0.06
    noise_time_s: float = 0.05
    tremor_std_m: float = 0.0008
    tremor_time_s: float = 0.015
    reaction_time_s: float = 0.5
    perception_delay_s: float = 0.25
    settle_time_s: float = 1.0
    move_time_s: float = 0.3
    size_gain_p: float = 0.2
    size_gain_i_per_s: float = 0.5
    log_gain_limit: float = 1.0
    initial_gain_error: float = 0.25
    gain_bias_std: float = 0.15
    misalignment_deg: float = 12.0
    orientation_gain_per_s: float = 0.5
    aim_error_limit_deg: float = 30.0
    orientation_wander_deg: float = 2.0
    orientation_wander_time_s: float = 2.0
    short_axis_tolerance: float = 0.05
    distinct_tolerance: float = 0.25
    size_threshold_pct: float = 90.0
    orientation_threshold_pct: float = 90.0
    hold_time_s: float = 0.5
    timeout_s: float = 20.0
    press_duration_s: float = 0.1
    free_axes_log_std: float = 0.5
    free_axes_time_s: float = 4.0
    free_rotation_deg_per_s: float = 15.0
    free_rotation_time_s: float = 2.0
    hand_stiffness_n_per_m: float = 300.0
    skill_spread: float = 0.3


@dataclass(frozen=True)
class OperatorSkill:
    """One simulated person, drawn from the seed.

    Attributes
    ----------
    level : skill as a z-score (positive = better than the typical person).
    noise_fraction : motor noise std. deviation / wiggle amplitude.
    tremor_std_m : tremor std. deviation at the device, m.
    misalignment_deg : typical initial misalignment of the motion frame, deg.
    quadrature_jitter_deg : steadiness of the elliptical stroke, deg.
    size_gain_p : proportional gain on the log size error.
    size_gain_i_per_s : integral gain on the log size error, 1/s.
    orientation_gain_per_s : rate of the orientation correction, 1/s.
    gain_bias : persistent log gain error (the person's sense of size), per rank (3,).
    freq_centres_hz : (8,) centre frequencies of the person's sinusoids, Hz.
    """

    level: float
    noise_fraction: float
    tremor_std_m: float
    misalignment_deg: float
    quadrature_jitter_deg: float
    size_gain_p: float
    size_gain_i_per_s: float
    orientation_gain_per_s: float
    gain_bias: tuple[float, float, float]
    freq_centres_hz: tuple[float, ...]

    @classmethod
    def draw(cls, rng: np.random.Generator, params: OperatorParams) -> OperatorSkill:
        """Draw a person: multipliers ``exp(spread (+-0.7 level + 0.7 own))``, clipped to [0.5, 2]."""
        level = float(rng.standard_normal())
        own = rng.standard_normal(7)
        c = math.sqrt(0.5)

        def worse(k: int) -> float:  # larger for less skilled people
            return float(np.clip(math.exp(params.skill_spread * (-c * level + c * own[k])), 0.5, 2))

        def better(k: int) -> float:  # larger for more skilled people
            return float(np.clip(math.exp(params.skill_spread * (c * level + c * own[k])), 0.5, 2))

        span = params.freq_max_hz - params.freq_min_hz
        lo = params.freq_min_hz + 0.15 * span
        hi = params.freq_max_hz - 0.15 * span
        bias = rng.normal(0.0, params.gain_bias_std, 3)
        return cls(
            level=level,
            noise_fraction=params.noise_fraction * worse(0),
            tremor_std_m=params.tremor_std_m * worse(1),
            misalignment_deg=params.misalignment_deg * worse(2),
            quadrature_jitter_deg=params.quadrature_jitter_deg * worse(3),
            size_gain_p=params.size_gain_p * better(4),
            size_gain_i_per_s=params.size_gain_i_per_s * better(5),
            orientation_gain_per_s=params.orientation_gain_per_s * better(6),
            gain_bias=(float(bias[0]), float(bias[1]), float(bias[2])),
            freq_centres_hz=tuple(float(f) for f in rng.uniform(lo, hi, _N_FREQ)),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for the session's ``device_info``)."""
        d = asdict(self)
        d["gain_bias"] = list(self.gain_bias)
        d["freq_centres_hz"] = list(self.freq_centres_hz)
        return d


@dataclass(frozen=True)
class Press:
    """A press of button 1: loop time (s), the view's trial number and why (``accuracy``/``timeout``)."""

    t: float
    trial: int
    reason: str


@dataclass
class _Task:
    """What the person is asked to do: a reference (or none: a free demonstration)."""

    key: int
    t_seen: float  # loop time the reference first appeared, s
    trial: int
    axes: np.ndarray | None
    frame: np.ndarray | None


class SimulatedOperator:
    """A simulated person holding the haptic device (the ``sim`` source).

    Parameters
    ----------
    device : how device deviations map to the marker (scale ``s``, rotation ``R``): the
        person wants marker deviations and moves the device by ``R^T m / s``.
    method : the method parameters; ``sigma_min`` tells which reference axes are short and
        the ``sigma`` range bounds the free demonstration. None: learnt from the display
        (see the module docstring), starting from the built-in defaults.
    seed : draws the person and their motion.
    params : the population's behaviour.
    """

    name = "sim"
    clocked = True

    def __init__(
        self,
        device: DeviceParams,
        method: MethodParams | None = None,
        seed: int = 0,
        params: OperatorParams | None = None,
    ) -> None:
        from scipy.spatial.transform import Rotation

        self.device = device
        self.params = params or OperatorParams()
        self.seed = int(seed)
        self._method_known = method is not None
        method = method or MethodParams()
        self._sigma_min = method.sigma_min_m
        self._sigma_min_seen = math.inf
        self._sigma_max = method.sigma_max_m
        self._rotation_t = device.rotation.T.copy()  # R^T: base -> device
        person_ss, step_ss, trial_ss = np.random.SeedSequence(self.seed).spawn(3)
        person_rng = np.random.default_rng(person_ss)
        self.skill = OperatorSkill.draw(person_rng, self.params)
        self._rng = np.random.default_rng(step_ss)
        self._trial_rng = np.random.default_rng(trial_ss)
        w = np.asarray(self.params.component_weights, dtype=float)
        self._weights = w * math.sqrt(2.0 / float(np.sum(w * w)))  # unit variance
        self._centres = np.asarray(self.skill.freq_centres_hz)
        self._quad_sign = 1.0 if person_rng.random() < 0.5 else -1.0
        self._freq = self._centres.copy()
        self._phase = person_rng.uniform(0.0, 2.0 * math.pi, _N_FREQ)
        self._quad = 0.0  # rad, deviation from a quarter period
        self._amp_jitter = np.zeros(3)
        self._noise = np.zeros(3)
        self._tremor = np.zeros(3)
        self._wander = np.zeros(3)  # rotation vector, rad, in the aim's own frame
        self._free_log_axes = np.log(self._free_centre()) + person_rng.normal(
            0.0, self.params.free_axes_log_std, 3
        )
        self._free_omega = np.zeros(3)
        self._free_frame = Rotation.from_rotvec(person_rng.normal(0.0, 1.0, 3)).as_matrix()
        self._motion = np.eye(3)  # the frame the hand moves in (columns: directions)
        self._aim = np.eye(3)  # where the person means to move
        self._aim_base = np.eye(3)  # the reference frame (sign variant) the aim is near
        self._amp = np.zeros(3)  # current wiggle std. deviation per direction, marker m
        self._integral = np.zeros(3)
        self._log_error = np.zeros(3)
        self._gain_offset = np.zeros(3)
        self._wiggled = np.zeros(3, dtype=bool)
        self._distinct = np.zeros(3, dtype=bool)
        self._force = np.zeros(3)
        self._task: _Task | None = None  # None: idle (not started yet)
        self._t_adopted = 0.0
        self._pending: deque[_Task] = deque()
        self._history: deque[tuple[int, OperatorView]] = deque(maxlen=_HISTORY_MAX)
        self._key = 0
        self._last_seen: tuple[int, np.ndarray | None, np.ndarray | None] | None = None
        self._implicit_start = False
        self._hold_since: float | None = None
        self._pressed_key = -1
        self._press_until = -math.inf
        self._last_t: float | None = None
        self._last_sample: DeviceSample | None = None
        self._seq = 0
        self.presses: list[Press] = []
        #: [t0, t1) spans (s) over which the person holds button 2 ("record" over a prior).
        self.overwrite_spans: tuple[tuple[float, float], ...] = ()

    @classmethod
    def from_params(
        cls, params: Params, seed: int = 0, operator: OperatorParams | None = None
    ) -> SimulatedOperator:
        """A simulated operator for resolved run parameters (device and method)."""
        return cls(params.device, params.method, seed, operator)

    # ---------------------------------------------------------------- the protocol

    def start(self) -> None:
        """Nothing to open; the person starts idle and begins after a reaction time."""

    def stop(self) -> None:
        """Release: zero force. Safe to call twice."""
        self._force = np.zeros(3)

    def device_info(self) -> dict[str, Any]:
        """Model and seed (and the drawn person), for the session's ``device_info``."""
        return {"model": "simulated operator", "seed": self.seed, "skill": self.skill.to_dict()}

    def send_force(self, force: np.ndarray) -> None:
        """The feedback force (3,) N, device frame; it pushes the hand by ``f / k_hand``."""
        f = np.asarray(force, dtype=np.float64).reshape(3)
        self._force = f if np.all(np.isfinite(f)) else np.zeros(3)

    def observe(self, view: OperatorView) -> None:
        """What the screen shows at loop time ``view.t``; the person acts on it later."""
        ident = (view.trial, view.reference_axes, view.reference_frame)
        if self._last_seen is None or not _same_task(self._last_seen, ident):
            self._key += 1
            axes = None if view.reference_axes is None else np.array(view.reference_axes, float)
            frame = None if view.reference_frame is None else np.array(view.reference_frame, float)
            if self._implicit_start and self._task is None:
                # The person had not started anything yet: the first view replaces the
                # implicit free start scheduled at the first read.
                self._pending.clear()
                self._implicit_start = False
            self._pending.append(_Task(self._key, float(view.t), view.trial, axes, frame))
            self._last_seen = (view.trial, axes, frame)
        if not self._method_known and view.commanded_axes is not None:
            # c >= sigma_min always, with equality at warm-up and for still axes.
            smallest = float(np.min(view.commanded_axes))
            if smallest > 0:
                self._sigma_min_seen = min(self._sigma_min_seen, smallest)
                self._sigma_min = self._sigma_min_seen
        self._history.append((self._key, view))

    def read(self, t: float) -> DeviceSample:
        """The device deviation (3,) m (device frame) and buttons at loop time ``t`` s.

        Raises
        ------
        ValueError
            if ``t`` goes back in time.
        """
        t = float(t)
        if self._last_t is None:
            self._last_t = t
            if not self._pending:
                # No view yet: unless one arrives, the person starts a free demonstration.
                self._pending.append(_Task(0, t, -1, None, None))
                self._implicit_start = True
            dt = 0.0
        else:
            dt = t - self._last_t
            if dt < 0:
                raise ValueError(f"simulated operator read at t = {t} s after {self._last_t} s")
            if dt == 0 and self._last_sample is not None:
                return self._last_sample
        self._last_t = t
        position, buttons = self._step(t, dt)
        self._seq += 1
        self._last_sample = DeviceSample(position, buttons, self._seq, t)
        return self._last_sample

    # ---------------------------------------------------------------- the person

    @property
    def trial_started_at(self) -> float | None:
        """Loop time (s) the current task's reference appeared, or None while idle."""
        return None if self._task is None else self._task.t_seen

    def _free_centre(self) -> float:
        return math.sqrt(self._sigma_min * self._sigma_max)

    def _step(self, t: float, dt: float) -> tuple[np.ndarray, int]:
        p = self.params
        z = self._rng.standard_normal(_N_NORMALS)  # always the same amount: see the docstring

        while self._pending and self._pending[0].t_seen + p.reaction_time_s <= t + 1e-9:
            self._adopt(self._pending.popleft(), t)

        view = self._perceived(t)
        self._advance_processes(dt, z)
        dtc = min(dt, _MAX_CONTROL_STEP_S)
        task = self._task
        corrected = (
            task is not None
            and task.axes is not None
            and view is not None
            and view[1].valid
            and t - self._t_adopted >= p.settle_time_s
        )
        if corrected:
            # The commanded ellipsoid is judged against the reference the person has in mind,
            # even if the screen already shows the next one (they have not noticed yet).
            assert task is not None and view is not None and task.axes is not None
            self._correct(task, view[1], dtc)
        buttons = self._buttons(t, task, view)

        # Where the person means to move and how much.
        if task is None:
            target_amp = np.zeros(3)
            target_frame = self._motion
        elif task.axes is None:
            target_amp = np.exp(self._free_log_axes)
            target_frame = self._free_frame
        else:
            log_gain = self._gain_offset + self._integral
            if corrected:
                log_gain = log_gain + self.skill.size_gain_p * self._log_error
            log_gain = np.clip(log_gain, -p.log_gain_limit, p.log_gain_limit)
            target_amp = np.where(self._wiggled, task.axes * np.exp(log_gain), 0.0)
            target_frame = self._aim @ _expm(self._wander)

        alpha = 1.0 - math.exp(-dt / p.move_time_s)
        self._amp += alpha * (target_amp - self._amp)
        rel = self._motion.T @ target_frame
        self._motion = self._motion @ _expm(alpha * _logm(rel))

        # The motion: unit-variance band-limited signal per direction, scaled.
        ph = self._phase
        w = self._weights
        quad = self._quad_sign * (0.5 * math.pi + self._quad)
        signal = np.array(
            [
                w[0] * math.sin(ph[0]) + w[1] * math.sin(ph[2]) + w[2] * math.sin(ph[3]),
                w[0] * math.sin(ph[0] + quad) + w[1] * math.sin(ph[4]) + w[2] * math.sin(ph[5]),
                w[0] * math.sin(ph[1]) + w[1] * math.sin(ph[6]) + w[2] * math.sin(ph[7]),
            ]
        )
        amp = self._amp * np.exp(self._amp_jitter)
        u = amp * (signal + self.skill.noise_fraction * self._noise)
        marker = self._motion @ u  # marker deviation, base frame, m
        d = (self._rotation_t @ marker) / self.device.scale + self._tremor
        if math.isfinite(p.hand_stiffness_n_per_m):
            d = d + self._force / p.hand_stiffness_n_per_m
        return d, buttons

    def _perceived(self, t: float) -> tuple[int, OperatorView] | None:
        """The newest view at least a perception delay old (older ones are dropped)."""
        horizon = t - self.params.perception_delay_s + 1e-9
        h = self._history
        while len(h) >= 2 and h[1][1].t <= horizon:
            h.popleft()
        if h and h[0][1].t <= horizon:
            return h[0]
        return None

    def _advance_processes(self, dt: float, z: np.ndarray) -> None:
        """The slow random processes (exact Ornstein-Uhlenbeck steps, any dt) and the phases."""
        p = self.params
        s = self.skill

        def ou(x: np.ndarray | float, tau: float, std: float, zz: np.ndarray | float):
            a = math.exp(-dt / tau)
            return x * a + std * math.sqrt(max(0.0, 1.0 - a * a)) * zz

        self._freq = np.clip(
            self._centres
            + ou(self._freq - self._centres, p.freq_drift_time_s, p.freq_drift_std_hz, z[_Z_FREQ]),
            p.freq_min_hz,
            p.freq_max_hz,
        )
        self._phase = np.mod(self._phase + 2.0 * math.pi * self._freq * dt, 2.0 * math.pi)
        self._quad = float(
            ou(self._quad, p.quadrature_time_s, math.radians(s.quadrature_jitter_deg), z[_Z_QUAD])
        )
        self._amp_jitter = ou(
            self._amp_jitter, p.amplitude_jitter_time_s, p.amplitude_jitter, z[_Z_AMP]
        )
        self._noise = ou(self._noise, p.noise_time_s, 1.0, z[_Z_NOISE])
        self._tremor = ou(self._tremor, p.tremor_time_s, s.tremor_std_m, z[_Z_TREMOR])
        wander_std = math.radians(p.orientation_wander_deg) / math.sqrt(3.0)
        self._wander = ou(self._wander, p.orientation_wander_time_s, wander_std, z[_Z_WANDER])
        lo, hi = math.log(0.5 * self._sigma_min), math.log(self._sigma_max)
        self._free_log_axes = np.clip(
            math.log(self._free_centre())
            + ou(
                self._free_log_axes - math.log(self._free_centre()),
                p.free_axes_time_s,
                p.free_axes_log_std,
                z[_Z_FREE_AXES],
            ),
            lo,
            hi,
        )
        rot_std = math.radians(p.free_rotation_deg_per_s) / math.sqrt(3.0)
        self._free_omega = ou(self._free_omega, p.free_rotation_time_s, rot_std, z[_Z_FREE_ROT])
        self._free_frame = _expm(self._free_omega * dt) @ self._free_frame

    def _adopt(self, task: _Task, t: float) -> None:
        """Start acting on a new reference (or a free demonstration)."""
        p = self.params
        self._task = task
        self._t_adopted = t
        self._hold_since = None
        self._integral = np.zeros(3)
        self._log_error = np.zeros(3)
        if task.axes is None:
            self._free_frame = self._motion.copy()  # carry on from where the hand is
            self._wiggled = np.ones(3, dtype=bool)
            return
        axes = task.axes
        assert task.frame is not None
        self._wiggled = axes > self._sigma_min * (1.0 + p.short_axis_tolerance)
        self._distinct = _distinct(axes, p.distinct_tolerance)
        self._gain_offset = np.asarray(self.skill.gain_bias) + self._trial_rng.normal(
            0.0, p.initial_gain_error, 3
        )
        mis = self._trial_rng.normal(0.0, math.radians(self.skill.misalignment_deg), 3)
        aim = task.frame @ _expm(mis / math.sqrt(3.0))
        # Moving along -axis is the same wiggle: aim at the sign variant nearest the hand.
        rel = np.diag(self._motion.T @ aim)
        best = max(_D2, key=lambda s: float(np.dot(s, rel)))
        self._aim_base = task.frame * best
        self._aim = self._limit_aim(aim * best)

    def _correct(self, task: _Task, view: OperatorView, dt: float) -> None:
        """Size and orientation corrections from what was seen a perception delay ago.

        The person judges the commanded ellipsoid against the reference direction by
        direction, not by rank: the size along reference axis ``i`` is the commanded
        ellipsoid's extent along it, ``sqrt(sum_j c_j^2 (q_j . r_i)^2)``, and each reference
        axis is compared with the commanded axis that points most nearly the same way. (By
        rank, a moment when the second axis is wiggled more than the first would read as a
        90 degree turn and send the hand the wrong way.)
        """
        assert task.axes is not None and task.frame is not None
        ref = task.frame
        c = np.asarray(view.commanded_axes, dtype=float)
        com = np.asarray(view.commanded_frame, dtype=float)
        dots = com.T @ ref  # dots[j, i] = q_j . r_i
        extent = np.sqrt(np.einsum("j,ji->i", c * c, dots * dots))
        err = np.where(self._wiggled, np.log(task.axes / np.maximum(extent, 1e-9)), 0.0)
        self._log_error = err
        lim = self.params.log_gain_limit
        self._integral = np.clip(
            self._integral + self.skill.size_gain_i_per_s * err * dt, -lim, lim
        )
        # Turn the commanded principal directions toward the reference's: only the axes
        # the reference defines (distinct ones), weighted by how well the display shows them.
        pairing = max(_PERMUTATIONS, key=lambda perm: float(np.sum(np.abs(dots[perm, _RANKS]))))
        seen = _distinct_weight(c, self.params.distinct_tolerance)
        omega = np.zeros(3)
        used = 0
        for i in range(3):
            if not self._distinct[i]:
                continue
            used += 1
            j = pairing[i]
            qj = com[:, j] if dots[j, i] >= 0 else -com[:, j]
            omega += seen[j] * np.cross(qj, ref[:, i])
        if used == 0:
            return
        # One defining axis: its cross product is the whole correction; three: each rotation
        # is seen by two axes, hence the half (the usual rotation-error vector).
        omega *= 1.0 if used == 1 else 0.5
        aim = _expm(self.skill.orientation_gain_per_s * omega * dt) @ self._aim
        self._aim = self._limit_aim(aim)

    def _limit_aim(self, aim: np.ndarray) -> np.ndarray:
        """The person knows where the reference points: they never aim further from it than
        ``aim_error_limit_deg`` (a tilt seen on a near-round ellipsoid is not followed round)."""
        err = _logm(self._aim_base.T @ aim)
        angle = float(np.linalg.norm(err))
        limit = math.radians(self.params.aim_error_limit_deg)
        if angle <= limit:
            return aim
        return self._aim_base @ _expm(err * (limit / angle))

    def _buttons(self, t: float, task: _Task | None, view: tuple[int, OperatorView] | None) -> int:
        p = self.params
        if task is not None and task.axes is not None and self._pressed_key != task.key:
            reason = ""
            v = view[1] if view is not None and view[0] == task.key else None
            if (
                v is not None
                and v.valid
                and v.size_accuracy is not None
                and v.orientation_accuracy is not None
                and v.size_accuracy >= p.size_threshold_pct
                and v.orientation_accuracy >= p.orientation_threshold_pct
            ):
                if self._hold_since is None:
                    self._hold_since = t
                if t - self._hold_since >= p.hold_time_s - 1e-9:
                    reason = "accuracy"
            else:
                self._hold_since = None
            if not reason and t - task.t_seen >= p.timeout_s - 1e-9:
                reason = "timeout"
            if reason:
                self._pressed_key = task.key
                self._press_until = t + p.press_duration_s
                self.presses.append(Press(t, task.trial, reason))
        held = any(a <= t < b for a, b in self.overwrite_spans)
        return (1 if t < self._press_until - 1e-9 else 0) | (2 if held else 0)


def _same_task(
    a: tuple[int, np.ndarray | None, np.ndarray | None],
    b: tuple[int, np.ndarray | None, np.ndarray | None],
) -> bool:
    if a[0] != b[0]:
        return False
    for x, y in ((a[1], b[1]), (a[2], b[2])):
        if (x is None) != (y is None):
            return False
        if x is not None and not np.array_equal(x, y):
            return False
    return True


def _distinct(axes: np.ndarray, tol: float) -> np.ndarray:
    """(3,) bool: axes that differ from both others by more than ``tol`` relative."""
    return _distinct_weight(axes, tol) >= 1.0


def _distinct_weight(axes: np.ndarray, tol: float) -> np.ndarray:
    """(3,) in [0, 1]: how clearly each axis differs from the others (1 = by ``tol`` or more)."""
    out = np.empty(3)
    for i in range(3):
        gap = min(abs(axes[i] - axes[j]) for j in range(3) if j != i)
        out[i] = min(1.0, gap / (tol * max(axes[i], 1e-12)))
    return out


def _expm(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (3,) rad (Rodrigues)."""
    theta = math.sqrt(float(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx)


def _logm(r: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) rad of a rotation matrix (robust near pi through scipy)."""
    from scipy.spatial.transform import Rotation

    cos = (float(np.trace(r)) - 1.0) / 2.0
    if cos > 0.99:  # small angles (the common case): the skew part, exact to rounding
        s = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
        sin = float(np.linalg.norm(s))
        if sin < 1e-15:
            return np.zeros(3)
        return s * (math.asin(min(sin, 1.0)) / sin)
    return Rotation.from_matrix(r).as_rotvec()
