"""What a controller executes: its first-order filter on the commanded stiffness and damping.

Controllers do not jump to a new K: each control tick they move their current value a
fixed share ``a`` of the way to the command, ``x <- x + a (c - x)``, separately for K and D
(and the pose). Between two published samples the command is held, so after ``Δt`` seconds
at ``f`` ticks per second the executed value is exactly::

    x(t + Δt) = c + (1 - a)^(f Δt) (x(t) - c)

Sources of the shares:

* franka_ros ``cartesian_impedance_example_controller`` (develop c11f000, header l.44,
  update l.188-199): ``filter_params_ = 0.005`` per 1 kHz tick on stiffness, damping,
  position and orientation; the same in franka_ros2 (jazzy v3.4.0, hpp l.85).
* matthias-mayr/Cartesian-Impedance-Controller (ros1 3c6b616,
  ``src/cartesian_impedance_controller.cpp`` l.37-53, 354-402): ``filtering/stiffness = p``
  (default 0.1: the share of the remaining gap closed per second) at ``update_frequency``
  (default 500 Hz), ``step = 1 / (κ f + 1)`` with ``κ = -1 / ln(1 - p)``; one filter for K
  and D together.

Since D is filtered on its own, it is not the damping of the executed K: with
``D = 2 ζ sqrt(K)``, a linear filter of D stays below ``2 ζ sqrt`` of the filtered K while K
rises (sqrt is concave), so the executed damping ratio dips below the requested one.
:func:`executed_damping_ratio` measures that.

Shapes: ``t (N,)`` s, matrices ``(N, 3, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CommandFilter:
    """A controller's per-tick first-order filter.

    Attributes
    ----------
    step : ``a``, the share of the gap closed per tick, in (0, 1].
    tick_hz : ``f``, control ticks per second.
    source : where the figures come from.
    """

    step: float
    tick_hz: float
    source: str

    @property
    def time_constant_s(self) -> float:
        """``τ = -1 / (f ln(1 - a))``, s (0 for ``a = 1``: no filtering)."""
        return 0.0 if self.step >= 1.0 else -1.0 / (self.tick_hz * math.log1p(-self.step))

    @classmethod
    def from_time_constant(cls, tau_s: float, tick_hz: float, source: str) -> CommandFilter:
        """The filter of time constant ``tau_s`` (0: none) at ``tick_hz``."""
        step = 1.0 if tau_s <= 0 else -math.expm1(-1.0 / (tau_s * tick_hz))
        return cls(step, tick_hz, source)

    @classmethod
    def mayr(cls, p_per_s: float = 0.1, update_hz: float = 500.0) -> CommandFilter:
        """Mayr's ``filtering/*`` parameter ``p`` at ``update_frequency`` (its formula)."""
        if p_per_s >= 1.0:
            return cls(1.0, update_hz, "filtering = 1: no filter")
        kappa = -1.0 / math.log(1.0 - min(p_per_s, 0.999999))
        return cls(
            1.0 / (kappa * update_hz + 1.0),
            update_hz,
            f"Cartesian-Impedance-Controller filtering {p_per_s:g}/s at {update_hz:g} Hz",
        )

    def as_dict(self) -> dict[str, object]:
        return {
            "step_per_tick": self.step,
            "tick_hz": self.tick_hz,
            "time_constant_s": self.time_constant_s,
            "source": self.source,
        }


def filtered(
    t: np.ndarray, command: np.ndarray, f: CommandFilter, initial: np.ndarray | None = None
) -> np.ndarray:
    """The executed values at the sample times ``t`` for commands held between them.

    ``command[i]`` is published at ``t[i]``; the value at ``t[i]`` is the one just before it
    takes effect. The executed value starts at ``initial`` (the controller's own state when
    the first command arrives; None: ``command[0]``, as if it already held it). Any trailing
    shape; ``initial`` has the shape of one command.
    """
    c = np.asarray(command, dtype=float)
    start = c[0] if initial is None else np.asarray(initial, dtype=float)
    if f.step >= 1.0:
        return c.copy()
    if len(t) < 2:
        return start[None].copy()
    dt = np.diff(t)
    keep = (1.0 - f.step) ** (dt * f.tick_hz)
    if np.ptp(dt) <= 1e-9 * dt.max():
        # A uniform grid: x_i = k x_(i-1) + (1 - k) c_(i-1), x_0 = c_0, as one IIR filter.
        from scipy.signal import lfilter

        k = float(keep.mean())
        flat = c.reshape(len(c), -1)
        # lfilter's state is y[0] here (b[0] = 0): the executed value before the first command
        y, _ = lfilter([0.0, 1.0 - k], [1.0, -k], flat, axis=0, zi=start.reshape(1, -1))
        return y.reshape(c.shape)
    out = np.empty_like(c)
    out[0] = x = start
    for i in range(1, len(t)):
        x = c[i - 1] + keep[i - 1] * (x - c[i - 1])
        out[i] = x
    return out


def executed_damping_ratio(k_unit: np.ndarray, d_unit: np.ndarray) -> np.ndarray:
    """Per sample, the smallest modal damping ratio ``min_i v_iᵀ D v_i / (2 sqrt(λ_i))`` over
    the eigenpairs ``(λ_i, v_i)`` of K, both in unit-mass coordinates; (N,)."""
    lam, vec = np.linalg.eigh(k_unit)
    modal = np.einsum("nji,njk,nki->ni", vec, d_unit, vec)
    return (modal / (2.0 * np.sqrt(np.maximum(lam, 1e-300)))).min(axis=1)
