"""Loop period jitter of ``wiggle record`` at 100 Hz and 1 kHz, sim and udp sources.

Run: ``.venv/bin/python benchmarks/loop.py [--seconds 5]``

For each rate, in one run: the baseline is a bare paced loop (the same sleep-then-spin
pacing doing no work: the timer's own jitter on this machine); then the recorder with the
simulated operator, and with a UDP device bridge (``examples/udp_device.py`` sending a
sine on loopback at twice the loop rate). Figures are |period - nominal| percentiles over
all ticks; the goal at 100 Hz is a 99th percentile under 1 ms. With the viewer extra
installed, the recorder with the simulated operator runs again with the live viewer on
(``--viewer FILE.rrd``: its thread sends the 3D scene at 30 Hz and every tick's time series),
beside the same loop with it off.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiggle.devices.sim import SimulatedOperator  # noqa: E402
from wiggle.devices.udp import UdpSource  # noqa: E402
from wiggle.params import Params  # noqa: E402
from wiggle.recorder import Recorder, RecordOptions, _sleep_until  # noqa: E402


def bare_loop(rate: float, seconds: float) -> np.ndarray:
    dt = 1.0 / rate
    n = int(seconds * rate)
    t0 = time.perf_counter()
    stamps = np.empty(n)
    for k in range(n):
        _sleep_until(t0 + k * dt)
        stamps[k] = time.perf_counter()
    return np.abs(np.diff(stamps) - dt)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def record(source, params: Params, seconds: float, tmp: Path, viewer: bool = False) -> np.ndarray:
    out = tmp / f"loop-{time.monotonic_ns()}.h5"
    live = None
    if viewer:
        from wiggle.viewer.live import LiveViewer

        live = LiveViewer.for_recording(
            str(out.with_suffix(".rrd")), None, None, np.zeros(3), params
        )
    recorder = Recorder(source, params, out, options=RecordOptions(duration_s=seconds))
    summary = recorder.run(on_frame=None if live is None else live.offer)
    if live is not None:
        live.close()
    return summary.period_errors_s


def have_viewer() -> bool:
    try:
        import rerun  # noqa: F401
    except ImportError:
        return False
    return True


def stats(e: np.ndarray) -> tuple[float, float, float]:
    return tuple(float(np.percentile(e, q) * 1e3) for q in (50, 99, 100))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    print(f"{'rate':>6s} {'loop':32s}{'p50 ms':>9s}{'p99 ms':>9s}{'max ms':>9s}{'p99 / bare':>12s}")
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for rate in (100.0, 1000.0):
            params = Params().with_method(rate_hz=rate)
            rows = [("bare paced loop (baseline)", bare_loop(rate, args.seconds))]
            rows.append(
                (
                    "record, sim",
                    record(
                        SimulatedOperator.from_params(params, seed=1), params, args.seconds, tmp
                    ),
                )
            )
            if have_viewer():
                rows.append(
                    (
                        "record, sim, viewer on (.rrd)",
                        record(
                            SimulatedOperator.from_params(params, seed=1),
                            params,
                            args.seconds,
                            tmp,
                            viewer=True,
                        ),
                    )
                )
            port = free_port()
            sender = subprocess.Popen(
                [
                    sys.executable,
                    str(ROOT / "examples" / "udp_device.py"),
                    "--port",
                    str(port),
                    "--sine",
                    "0.02:1.5",
                    "--rate",
                    str(2 * rate),
                    "--duration",
                    str(args.seconds + 3),
                    "--print-every",
                    "1000000",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                rows.append(
                    ("record, udp", record(UdpSource("127.0.0.1", port), params, args.seconds, tmp))
                )
            finally:
                sender.kill()
                sender.wait()
            base_p99 = stats(rows[0][1])[1]
            for name, errors in rows:
                p50, p99, mx = stats(errors)
                print(f"{rate:6.0f} {name:32s}{p50:9.3f}{p99:9.3f}{mx:9.3f}{p99 / base_p99:12.2f}")


if __name__ == "__main__":
    main()
