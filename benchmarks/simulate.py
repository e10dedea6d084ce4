"""Simulated seconds per wall second of ``wiggle simulate``'s arm at 1 kHz, on one core.

Run: ``.venv/bin/python benchmarks/simulate.py [--seconds 10] [--repeats 5]``

In one run, interleaved repeat by repeat so the machine's load falls on all alike:

* ``physics only``: the baseline, MuJoCo stepping the Panda with constant torques (the
  engine's own cost, ``mj_step1`` + ``mj_step2``);
* ``arm + controller``: :func:`wiggle.robot.run.execute`, the impedance law every tick
  (what ``simulate`` runs), a varying profile, no pushes;
* the same with a push every second and the responses kept.

Printed: median wall time per simulated second and the real-time factor (goal: at least
20x), and the controller's cost beside the baseline's (a ratio). Memory: the run's peak
resident set before and after a profile 4x as long (it should not grow beyond the trace).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mujoco  # noqa: E402

from wiggle.robot.ik import solve_pose  # noqa: E402
from wiggle.robot.model import load_arm  # noqa: E402
from wiggle.robot.run import Commands, Push, execute  # noqa: E402

AT = np.array([0.5, 0.0, 0.4])
FLANGE_DOWN = np.diag([1.0, -1.0, -1.0])


def commands(seconds: float) -> Commands:
    n = int(seconds * 1000)
    t = np.arange(n) / 1000.0
    g = 300.0 + 200.0 * np.sin(t)
    k = np.zeros((n, 3, 3))
    k[:, 0, 0], k[:, 1, 1], k[:, 2, 2] = g, 600.0, 900.0
    d = 2.0 * np.sqrt(5.0 * k)
    position = np.tile(AT, (n, 1))
    position[:, 1] += 0.05 * np.sin(0.5 * t)
    return Commands(t, position, np.tile([1.0, 0, 0, 0], (n, 1)), k, d, 1000.0)


def physics_only(arm, q0, seconds: float) -> float:
    m, d = arm.model, arm.data
    mujoco.mj_resetData(m, d)
    d.qpos[arm.qpos] = q0
    mujoco.mj_forward(m, d)
    tau = d.qfrc_bias[arm.dofs].copy()
    start = time.perf_counter()
    for _ in range(int(seconds / arm.timestep_s)):
        mujoco.mj_step1(m, d)
        d.qfrc_applied[arm.dofs] = tau
        mujoco.mj_step2(m, d)
    return time.perf_counter() - start


def controlled(arm, q0, c: Commands, seconds: float, pushes: bool) -> float:
    p = tuple(Push(s + 0.2, 0.3, np.array([0.0, 0.0, 5.0])) for s in range(int(seconds)))
    w = tuple((s + 0.2, s + 0.5) for s in range(int(seconds))) if pushes else ()
    start = time.perf_counter()
    execute(arm, c, q0, seconds, pushes=p if pushes else (), windows=w)
    return time.perf_counter() - start


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    arm = load_arm("panda")
    q0, *_ = solve_pose(arm, AT, FLANGE_DOWN, arm.ready, 400)
    c = commands(args.seconds)
    times: dict[str, list[float]] = {"physics only": [], "arm + controller": [], "+ pushes": []}
    for _ in range(args.repeats):
        times["physics only"].append(physics_only(arm, q0, args.seconds))
        times["arm + controller"].append(controlled(arm, q0, c, args.seconds, False))
        times["+ pushes"].append(controlled(arm, q0, c, args.seconds, True))
    base = float(np.median(times["physics only"]))
    print(f"{args.seconds:g} simulated s at 1 kHz, {args.repeats} interleaved repeats, medians")
    print(f"{'':18} {'wall s':>8} {'us/step':>8} {'x real time':>12} {'/ physics':>10}")
    for name, values in times.items():
        wall = float(np.median(values))
        print(
            f"{name:18} {wall:8.3f} {wall / args.seconds * 1e3:8.1f} "
            f"{args.seconds / wall:12.1f} {wall / base:10.2f}"
        )
    before = peak_rss_mb()
    controlled(arm, q0, commands(4 * args.seconds), 4 * args.seconds, True)
    print(f"peak RSS {before:.0f} MB, after a 4x longer run {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
