"""The OpenHaptics servo loop under the recorder's load, on the compiled libHD stub at 1 kHz.

Run: ``.venv/bin/python benchmarks/servo.py [--seconds 10] [--runs 3]``

Each row runs for ``--seconds`` while the recorder's loop runs at 100 Hz with the live view
rendered (rich, 10 Hz) and the session flushed to HDF5 every 0.5 s:

* bare C callback (baseline): ``wg_bare_callback`` of hd_servo.c — read, write, check
  errors, nothing else — scheduled on the stub while the recorder runs with the simulated
  operator;
* wiggle, C callback: ``wg_servo_callback`` (the rules, the lock-free exchange), the
  recorder driving the device through it;
* wiggle, Python callback: the ctypes fallback, the same rules in Python.

Figures, from every tick's start time and duration (the callbacks record them):
callbacks over 1 ms (share of ticks), missed ticks (a gap of g ms between tick starts misses
round(g) - 1 ticks; share of the expected ticks), and p50/p99/max callback time in µs.
Medians over ``--runs`` runs; the ratios compare each row with the bare callback of the
same run.
"""

from __future__ import annotations

import argparse
import ctypes
import io
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rich.console import Console  # noqa: E402

from wiggle.devices import openhaptics as oh  # noqa: E402
from wiggle.devices.hd_servo import (  # noqa: E402
    ServoExchange,
    ServoState,
    bind_library,
    load_compiled,
)
from wiggle.devices.sim import SimulatedOperator  # noqa: E402
from wiggle.params import Params  # noqa: E402
from wiggle.recorder import Recorder, RecordOptions  # noqa: E402
from wiggle_cli.live_view import render_status  # noqa: E402


def build_stub(tmp: Path) -> Path:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        sys.exit("no C compiler for the libHD stub")
    out = tmp / "libHD.so"
    src = ROOT / "tests" / "devices" / "stub_hd" / "hd_stub.c"
    subprocess.run(
        [cc, "-shared", "-fPIC", "-O2", "-o", str(out), str(src), "-lpthread", "-lm"], check=True
    )
    return out


def recorder_load(source, seconds: float, tmp: Path) -> None:
    """The recorder at 100 Hz, live view rendered, HDF5 flushed every 0.5 s."""
    params = Params()
    console = Console(file=io.StringIO(), width=120)
    k_min, k_max = params.method.k_min_n_per_m, params.method.k_max_n_per_m
    rec = Recorder(
        source,
        params,
        tmp / f"s-{time.monotonic_ns()}.h5",
        options=RecordOptions(duration_s=seconds, flush_interval_s=0.5),
    )
    rec.run(lambda s: console.print(render_status(s, k_min, k_max)))


def figures(starts: list[float], durations: list[float]) -> dict[str, float]:
    t = np.asarray(starts)
    d = np.asarray(durations)
    gaps_ms = np.diff(t) * 1e3
    missed = np.maximum(np.rint(gaps_ms) - 1, 0).sum()
    expected = len(d) + missed
    return {
        "over_1ms_pct": 100.0 * float(np.mean(d > 1e-3)),
        "missed_pct": 100.0 * float(missed / expected),
        "p50_us": float(np.percentile(d, 50) * 1e6),
        "p99_us": float(np.percentile(d, 99) * 1e6),
        "max_us": float(d.max() * 1e6),
    }


def bare(libhd: Path, seconds: float, tmp: Path) -> dict[str, float]:
    servo = load_compiled()
    if servo is None:
        sys.exit("the compiled servo callback was not built (pip install -e . with a compiler)")
    lib = oh.load_library(str(libhd))
    h = lib.hdInitDevice(None)
    lib.hdEnable(oh.HD_FORCE_OUTPUT)
    st = ServoState()
    bind_library(st, lib, h)
    cb = oh.HDSchedulerCallback(ctypes.cast(servo.wg_bare_callback, ctypes.c_void_p).value)
    sched = lib.hdScheduleAsynchronous(cb, ctypes.addressof(st), oh.HD_MAX_SCHEDULER_PRIORITY)
    lib.hdStartScheduler()
    try:
        recorder_load(SimulatedOperator.from_params(Params(), seed=1), seconds, tmp)
    finally:
        st.stop = 1
        time.sleep(0.01)
        lib.hdStopScheduler()
        lib.hdUnschedule(sched)
        lib.hdDisableDevice(h)
    return figures(*ServoExchange(st).timings())


def wiggle_servo(libhd: Path, backend: str, seconds: float, tmp: Path) -> dict[str, float]:
    src = oh.OpenHapticsSource(library=str(libhd), backend=backend)
    recorder_load(src, seconds, tmp)  # the recorder starts and stops the device
    return figures(*src.servo_timings())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    names = ("bare C callback (baseline)", "wiggle, C callback", "wiggle, Python callback")
    results: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        libhd = build_stub(tmp)
        stub = ctypes.CDLL(str(libhd))  # the same object the binding loads: its test controls
        for _ in range(args.runs):
            for name, run in zip(
                names,
                (
                    lambda: bare(libhd, args.seconds, tmp),
                    lambda: wiggle_servo(libhd, "c", args.seconds, tmp),
                    lambda: wiggle_servo(libhd, "python", args.seconds, tmp),
                ),
                strict=True,
            ):
                stub.stub_reset()  # a fresh stub each row (its callback table is small)
                results[name].append(run())
    keys = ("over_1ms_pct", "missed_pct", "p50_us", "p99_us", "max_us")
    med = {n: {k: float(np.median([r[k] for r in rs])) for k in keys} for n, rs in results.items()}
    print(f"1 kHz stub servo, {args.seconds:g} s per row, medians of {args.runs} runs")
    print(
        f"{'callback':28s}{'>1 ms %':>9s}{'missed %':>10s}{'p50 µs':>9s}{'p99 µs':>9s}{'max µs':>10s}{'p99 / bare':>12s}"
    )
    base = med[names[0]]
    for n in names:
        m = med[n]
        print(
            f"{n:28s}{m['over_1ms_pct']:9.3f}{m['missed_pct']:10.3f}{m['p50_us']:9.1f}"
            f"{m['p99_us']:9.1f}{m['max_us']:10.1f}{m['p99_us'] / base['p99_us']:12.2f}"
        )


if __name__ == "__main__":
    main()
