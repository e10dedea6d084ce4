"""``wiggle demo``: the whole pipeline on a fresh machine, with the simulated operator."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from wiggle.authoring.compose import compose_files
from wiggle.compute import compute_profile
from wiggle.export import ExportOptions, export_profile
from wiggle.files.output import atomic_output, check_output
from wiggle.study.references import (
    ReferenceSet,
    across_conditions,
    dump_reference_set,
    first_repetitions,
    load_reference_set,
)
from wiggle.study.scoring import score_files
from wiggle_cli.compute import print_compute_summary
from wiggle_cli.console import fail, heading, out
from wiggle_cli.export import print_export_result
from wiggle_cli.record import print_summary, run_record
from wiggle_cli.score import condition_table

STUDY_PARAMS = "study-icar2021"
TRAJECTORY = "trajectory.csv"
STUDY_REFERENCES = "icar2021"
EXPORTED = "profile-principal-1khz.csv"
COMPOSED = "composed-xz.profile.h5"
OUTPUTS = (
    TRAJECTORY,
    "references.toml",
    "session.h5",
    "profile.h5",
    EXPORTED,
    EXPORTED + ".meta.json",
    "composition-references.toml",
    "demo-x.h5",
    "demo-z.h5",
    COMPOSED,
)
#: The composition's references (m; sigma_min of the study parameters is 0.08 m): a 1-DoF
#: cigar along x, one along z, and the 2-DoF disc in the x-z plane they compose to (its
#: frame turns y onto z: the quaternion of +90 degrees about x, (x, y, z, w)).
COMPOSITION_REFERENCES = """\
name = "composition"
[[reference]]
id = "x-1dof"
axes = [0.25, 0.08, 0.08]
plane = "horizontal"
angle_deg = 0.0
dof = 1
[[reference]]
id = "z-1dof"
axes = [0.25, 0.08, 0.08]
plane = "vertical"
angle_deg = 90.0
dof = 1
[[reference]]
id = "xz-2dof"
axes = [0.25, 0.25, 0.08]
rotation = [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]
dof = 2
"""


def demo_trajectory(duration_s: float = 300.0, knots: int = 61) -> str:
    """The demo's end-effector path, as CSV (``t,x,y,z,qx,qy,qz,qw``; s, m, base frame;
    quaternion x, y, z, w): a slow sweep across a Franka Panda's workspace in front of its
    base (x 0.45 m, y ±0.15 m, z 0.35-0.40 m), the flange pointing down and turning ±0.3 rad
    about the vertical with the sweep; held at its last point after ``duration_s``. So the
    profile has a pose a robot can take, and exports to a controller with no placement."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    t = np.linspace(0.0, duration_s, knots)
    phase = np.sin(2.0 * np.pi * t / 120.0)
    position = np.column_stack(
        [np.full_like(t, 0.45), 0.15 * phase, 0.375 + 0.025 * np.cos(2.0 * np.pi * t / 120.0)]
    )
    flange_down = Rotation.from_quat([1.0, 0.0, 0.0, 0.0])
    q = (Rotation.from_rotvec(np.outer(0.3 * phase, [0.0, 0.0, 1.0])) * flange_down).as_quat()
    rows = [",".join(f"{v:.9g}" for v in row) for row in np.column_stack([t, position, q])]
    return "t,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n"


def demo(
    directory: Path = typer.Argument(Path("wiggle-demo"), help="Directory for the demo's files."),
    seed: int = typer.Option(1, "--seed", help="Seed of the simulated operator and the order."),
    force: bool = typer.Option(False, "--force", help="Overwrite the demo's files."),
    trials: int | None = typer.Option(
        None,
        "--trials",
        min=1,
        help="Record only this many references, spread over the conditions "
        "\\[default: each distinct reference once].",
        show_default=False,
    ),
) -> None:
    """Run a short simulated user study: record, compute, score, export; then compose a
    2-DoF profile from two 1-DoF demonstrations and score it."""
    if directory.exists() and not directory.is_dir():
        fail(f"{directory}: exists and is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    # Every output is checked before any work, so a clash is found now, not after a minute.
    for name in OUTPUTS:
        check_output(directory / name, force)
    refs = first_repetitions(load_reference_set(STUDY_REFERENCES))
    if trials is not None:
        refs = across_conditions(refs, trials)
    ref_path = directory / "references.toml"
    with atomic_output(ref_path, force) as tmp:
        tmp.write_text(dump_reference_set(refs))
    trajectory = directory / TRAJECTORY
    with atomic_output(trajectory, force) as tmp:
        tmp.write_text(demo_trajectory())
    session = directory / "session.h5"
    heading(
        f"1. record {len(refs.references)} references with the simulated operator along "
        f"{trajectory.name} → {session}"
    )
    summary = run_record(
        session,
        "sim",
        STUDY_PARAMS,
        ref_path,
        seed,
        trajectory,
        f"sim-{seed}",
        None,
        True,
        False,
        "m",
        force,
        live_view=False,
    )
    print_summary(summary)
    profile = directory / "profile.h5"
    heading(f"2. compute → {profile}")
    print_compute_summary(compute_profile(session, profile, force=force))
    heading(f"3. score {profile} against its references")
    out.print(condition_table(score_files([profile])))
    exported = directory / EXPORTED
    heading(f"4. export principal frame + stiffness at 1 kHz, generic target → {exported}")
    options = ExportOptions(format="principal", rate_hz=1000.0, target="generic")
    check = export_profile(profile, None, options, check_only=True).report
    verdict = "pass" if check.ok else "fail: " + "; ".join(c.name for c in check.failed)
    margin = f"{check.margin:+.4g}" if check.margin is not None else "n/a"
    out.print(f"checks: {verdict} (stability margin {margin}, negative = stable)")
    if not check.ok:
        out.print("exporting with --clamp: clamped and rate-limited until the checks pass")
    result = export_profile(profile, exported, replace(options, clamp=not check.ok), force=force)
    print_export_result(result, check_only=False)
    _composition(directory, seed, force)


def _composition(directory: Path, seed: int, force: bool) -> None:
    """Step 5: two 1-DoF demonstrations (x, z) composed into one 2-DoF profile, scored."""
    refs_path = directory / "composition-references.toml"
    with atomic_output(refs_path, force) as tmp:
        tmp.write_text(COMPOSITION_REFERENCES)
    refs = load_reference_set(refs_path)
    by_id = refs.by_id()
    sessions = []
    for k, axis in enumerate(("x", "z")):
        one = refs_path.with_name(f".{axis}.references.toml")
        # Each demonstration is shown its own 1-DoF reference, twice: the person keeps
        # wiggling through the second, so both sessions span the composed trial.
        twice = tuple(replace(by_id[f"{axis}-1dof"], id=f"{axis}-1dof-r{r}") for r in (1, 2))
        one.write_text(dump_reference_set(ReferenceSet(twice, axis)))
        session = directory / f"demo-{axis}.h5"
        heading(f"5.{k + 1} record a 1-DoF demonstration along {axis} → {session}")
        try:
            summary = run_record(
                session, "sim", STUDY_PARAMS, one, seed + 1 + k, None, f"sim-{seed}",
                None, True, False, "m", force, live_view=False,
            )  # fmt: skip
        finally:
            one.unlink(missing_ok=True)
        print_summary(summary)
        sessions.append(session)
    composed = directory / COMPOSED
    heading(f"5.3 compose them in compliance space (covariances add) → {composed}")
    result = compose_files(sessions, composed, references=refs, reference_id="xz-2dof", force=force)
    out.print(
        f"{composed}: {result.rows} rows, {result.t_start:.2f} – {result.t_end:.2f} s",
        highlight=False,
    )
    heading("5.4 score the composition against the 2-DoF reference it was meant to make")
    out.print(condition_table(score_files([composed])))
