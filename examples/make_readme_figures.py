"""Regenerate the README's figures: docs/img/profile.png, ellipsoids.png, scores.png, robot.png.

- ``profile.png``: the bundled Fig. 3 example (``profiles/examples/fig3.csv``, a 1 Hz
  sinusoid along x from 4.5 s) computed with the paper's parameters and drawn in the
  paper's Fig. 3 layout.
- ``ellipsoids.png``: a short simulated study (one participant, the ICAR 2021 protocol's
  references at 0 and 90 degrees), recorded while the end-effector moves along an arc, its
  compliance ellipsoids drawn along the trajectory.
- ``scores.png``: that participant and two more, scored, in the Fig. 4 a/b layout.
- ``robot.png``: the same demonstration along a short arc in the Panda's workspace, simulated
  (``wiggle simulate --picture``) at its most anisotropic moment: the arm, the commanded and
  the realised compliance ellipsoids, the next 3 s of the path.

Everything is seeded: running it again gives the same pictures. About a minute::

    .venv/bin/python examples/make_readme_figures.py            # writes docs/img/*.png
    .venv/bin/python examples/make_readme_figures.py --out /tmp  # somewhere else
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from wiggle.compute import compute_profile
from wiggle.devices.sim import SimulatedOperator
from wiggle.files.csv_import import Trajectory
from wiggle.files.parameters import load_params
from wiggle.files.session import SessionReader
from wiggle.plots import FigureSize, plot_ellipsoids, plot_profile, plot_scores
from wiggle.recorder import Recorder, RecordOptions
from wiggle.study.references import ReferenceSet, first_repetitions, icar2021_references

REPO = Path(__file__).resolve().parent.parent
FIG3_CSV = REPO / "profiles" / "examples" / "fig3.csv"
#: ~800 x 500 px PNGs.
SIZE = FigureSize(8.0, 5.0, 100.0)
SEEDS = (1, 2, 3)


def study_references() -> ReferenceSet:
    """Each distinct reference of the study once, at 0 and 90 degrees (20 references)."""
    refs = first_repetitions(icar2021_references())
    return ReferenceSet(
        tuple(r for r in refs if r.conditions["angle_deg"] in (0.0, 90.0)), refs.name
    )


def arc(t0: float, duration_s: float) -> Trajectory:
    """A slow arc in front of the robot, rising a little (base frame, m), from ``t0`` s."""
    t = t0 + np.linspace(0.0, duration_s, 200)
    phi = np.linspace(-0.9, 0.9, len(t))
    position = np.column_stack(
        [0.5 + 1.5 * np.cos(phi) - 1.5, 1.5 * np.sin(phi), 0.3 + 0.1 * (t - t0) / duration_s]
    )
    return Trajectory(t, position)


def reach_arc(t0: float, duration_s: float) -> Trajectory:
    """A short arc within a Panda's reach, in front of it (base frame, m), from ``t0`` s."""
    t = t0 + np.linspace(0.0, duration_s, 400)
    phi = np.linspace(-1.0, 1.0, len(t)) * np.pi / 2
    position = np.column_stack(
        [0.5 + 0.05 * np.cos(phi), 0.25 * np.sin(phi), 0.35 + 0.1 * (t - t0) / duration_s]
    )
    return Trajectory(t, position)


def robot_picture(session: Path, work: Path, out: Path) -> Path:
    """The demonstration along ``reach_arc``, simulated; the picture at its most
    anisotropic valid sample."""
    from wiggle.files.profile import read_profile
    from wiggle.simulation import SimulateOptions, simulate

    with SessionReader(session) as reader:
        duration = float(reader.read(len(reader) - 1, len(reader)).t[-1])
    profile = work / "P1-reach.profile.h5"
    compute_profile(session, profile, trajectory=reach_arc(0.0, duration))
    p = read_profile(profile)
    gains = np.linalg.eigvalsh(p.stiffness)
    ratio = np.where(p.valid, gains[:, 2] / gains[:, 0], 0.0)
    t_probe = float(p.t[int(np.argmax(ratio))] - p.t[0])
    options = SimulateOptions(friction="off", playing=False, probe_at_s=(t_probe,), clamp=True)
    simulate(profile, options, picture=out, force=True)
    return out


def record_study(directory: Path) -> list[Path]:
    """Sessions of three simulated participants."""
    params = load_params("study-icar2021")
    refs = study_references()
    sessions = []
    for seed in SEEDS:
        path = directory / f"P{seed}.session.h5"
        options = RecordOptions(realtime=False, participant=f"P{seed}", seed=seed)
        source = SimulatedOperator.from_params(params, seed=seed)
        Recorder(source, params, path, refs, options=options).run()
        sessions.append(path)
    return sessions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img", help="directory")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="wiggle-readme-") as tmp:
        work = Path(tmp)
        fig3 = work / "fig3.profile.h5"
        compute_profile(FIG3_CSV, fig3, load_params("default"))
        results = [plot_profile(fig3, args.out / "profile.png", force=True, size=SIZE)]

        sessions = record_study(work)
        profiles = []
        for s in sessions:
            p = s.with_name(s.name.replace(".session", ".profile"))
            compute_profile(s, p)
            profiles.append(p)
        # The same demonstration as if the robot had moved along an arc meanwhile (the
        # perturbation does not depend on the end-effector's path, only the positions do).
        moving = work / "P1-arc.profile.h5"
        with SessionReader(sessions[0]) as reader:
            duration = float(reader.read(len(reader) - 1, len(reader)).t[-1])
        compute_profile(sessions[0], moving, trajectory=arc(0.0, duration))
        results.append(
            plot_ellipsoids(
                moving,
                args.out / "ellipsoids.png",
                every=6.0,
                view="path",
                force=True,
                size=SIZE,
            )
        )
        results.append(plot_scores(profiles, args.out / "scores.png", force=True, size=SIZE))
        robot = robot_picture(sessions[0], work, args.out / "robot.png")
        print(f"{robot}: {robot.stat().st_size / 1024:.0f} kB, the simulated Panda")
    for r in results:
        for w in r.warnings:
            print(f"warning: {w}")
        print(f"{r.output}: {r.output.stat().st_size / 1024:.0f} kB, {r.description}")


if __name__ == "__main__":
    main()
