"""Regenerate the README's viewer screenshots: docs/img/live.png, docs/img/replay.png and
docs/img/view-robot.png.

The README's 4-trial demo (``wiggle demo d --trials 4 --seed 3``) gives the session and its
profile; a live recording along the demo's trajectory with the study's references and the
Panda (``record --viewer live.rrd --robot panda``) gives the live screen. All three are
rendered by Rerun's headless viewer (Mesa's software Vulkan: ``apt-get install
mesa-vulkan-drivers``) in a fresh home, with no analytics and no welcome screen, at a moment
of their own (the live view mid-trial, the replays a second after a press, while the press
ellipsoid is held), and saved at 1280 x 720. Seeded: the same pictures every run. About two
minutes::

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

REPO = Path(__file__).resolve().parent.parent
WIGGLE = str(Path(sys.executable).parent / "wiggle")


def screenshot(rrd: Path, png: Path, at_s: float) -> None:
    """The whole window of the recording ``rrd`` at ``at_s`` s, as a 1280 x 720 PNG."""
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
        time.sleep(4)
        viewer.set_time("t", duration=at_s, play_state="paused")
        time.sleep(3)
        full = png.with_suffix(".full.png")
        viewer.save_screenshot(str(full))
    finally:
        viewer.quit()
    Image.open(full).convert("RGB").resize((1280, 720), Image.LANCZOS).save(png, optimize=True)
    full.unlink()


def run(*args: object) -> None:
    subprocess.run([WIGGLE, *map(str, args)], check=True, capture_output=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="wiggle-shots-") as tmp:
        d = Path(tmp)
        home = d / "home"
        os.environ.update(HOME=str(home), XDG_DATA_HOME=str(home / "share"))
        from wiggle.files.session import read_session, trials_from_events
        from wiggle.viewer.process import rerun_binary

        subprocess.run([rerun_binary(), "analytics", "disable"], capture_output=True, check=False)
        run("demo", d / "demo", "--trials", "4", "--seed", "3")
        live = d / "live.rrd"
        run(
            *("record", "-o", d / "s.h5", "--fast", "--seed", "3"),
            *("--references", "icar2021", "--params", "study-icar2021", "--duration", "20"),
            *("--trajectory", d / "demo" / "trajectory.csv", "--viewer", live),
            *("--robot", "panda"),
        )
        replay, arm = d / "replay.rrd", d / "arm.rrd"
        run("view", d / "demo" / "session.h5", "-o", replay)
        run("view", d / "demo" / "profile.h5", "--robot", "panda", "-o", arm)
        second = trials_from_events(read_session(d / "demo" / "session.h5").events)[1]
        args.out.mkdir(parents=True, exist_ok=True)
        screenshot(live, args.out / "live.png", 9.0)
        screenshot(replay, args.out / "replay.png", second.t_end + 1.0)
        screenshot(arm, args.out / "view-robot.png", second.t_end + 1.0)
    print(f"wrote live.png, replay.png and view-robot.png in {args.out}")


if __name__ == "__main__":
    main()
