"""Regenerate the README's viewer screenshots: docs/img/live.png and docs/img/replay.png.

A short simulated study along an arc (the ICAR 2021 references, the study preset) is recorded
with the live view written to a recording, then replayed with ``wiggle view``; both are
rendered by Rerun's headless viewer (Mesa's software Vulkan: ``apt-get install
mesa-vulkan-drivers``) in a fresh home, with no analytics and no welcome screen, at the
recording's end (a trial under way), and saved at 1280 x 720. Seeded: the same pictures every run. About a
minute::

    .venv/bin/python examples/make_viewer_screenshots.py            # writes docs/img/*.png
    .venv/bin/python examples/make_viewer_screenshots.py --out /tmp  # somewhere else
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
WIGGLE = str(Path(sys.executable).parent / "wiggle")


def screenshot(rrd: Path, png: Path) -> None:
    """The whole window of the recording ``rrd`` at its end, as a 1280 x 720 PNG."""
    import rerun as rr
    from PIL import Image

    from wiggle.viewer.process import free_port, rerun_binary

    viewer = rr.Viewer.spawn(
        headless=True, port=free_port(), executable_path=rerun_binary(), hide_welcome_screen=True
    )
    try:
        for _ in range(60):
            try:
                viewer.open(str(rrd))
                break
            except Exception:
                time.sleep(0.5)
        time.sleep(6)
        full = png.with_suffix(".full.png")
        viewer.save_screenshot(str(full))
    finally:
        viewer.quit()
    Image.open(full).convert("RGB").resize((1280, 720), Image.LANCZOS).save(png, optimize=True)
    full.unlink()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="wiggle-shots-") as tmp:
        d = Path(tmp)
        home = d / "home"
        os.environ.update(HOME=str(home), XDG_DATA_HOME=str(home / "share"))
        from wiggle.viewer.process import rerun_binary

        subprocess.run([rerun_binary(), "analytics", "disable"], capture_output=True, check=False)
        t = np.linspace(0.0, 40.0, 50)
        phi = np.linspace(-0.6, 0.6, len(t))
        traj = np.column_stack([t, 0.5 * np.cos(phi), 0.5 * np.sin(phi), 0.3 + 0.002 * t])
        np.savetxt(d / "arc.csv", traj, delimiter=",", header="t,x,y,z", comments="")
        live = d / "live.rrd"
        subprocess.run(
            [
                *(WIGGLE, "record", "-o", d / "s.h5", "--fast", "--seed", "3"),
                *("--references", "icar2021", "--params", "study-icar2021", "--duration", "40"),
                *("--trajectory", d / "arc.csv", "--viewer", live),
            ],
            check=True,
            capture_output=True,
        )
        replay = d / "replay.rrd"
        subprocess.run([WIGGLE, "view", d / "s.h5", "-o", replay], check=True, capture_output=True)
        args.out.mkdir(parents=True, exist_ok=True)
        screenshot(live, args.out / "live.png")
        screenshot(replay, args.out / "replay.png")
    print(f"wrote {args.out / 'live.png'} and {args.out / 'replay.png'}")


if __name__ == "__main__":
    main()
