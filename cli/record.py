"""``wiggle record``: the live loop with a device, the live view, and a crash-safe session."""

from __future__ import annotations

import signal
from pathlib import Path

import typer
from rich.live import Live

from wiggle.devices.factory import SourceSpecError, open_source
from wiggle.files.csv_import import load_trajectory
from wiggle.files.output import check_output, output_lock
from wiggle.files.parameters import load_params
from wiggle.recorder import Recorder, RecordOptions, RecordSummary
from wiggle.refine import Prior
from wiggle.study.references import check_demonstrable, load_reference_set, shuffled
from wiggle_cli.console import err, fail, out, progress_bar, wait_for_enter, warn
from wiggle_cli.live_view import render_status


def record(
    output: Path = typer.Option(
        ..., "-o", "--output", help="Session file to write (.h5).", show_default=False
    ),
    source: str = typer.Option(
        "sim", "--source", help="sim | csv:PATH | udp[:HOST:PORT] | openhaptics[:DEVICE]"
    ),
    params: Path | None = typer.Option(
        None,
        "--params",
        help="Parameter TOML or preset name, see `wiggle presets` (default: the default preset).",
    ),
    references: Path | None = typer.Option(
        None, "--references", help="Reference-set TOML or preset name (icar2021): study mode."
    ),
    seed: int | None = typer.Option(
        None, "--seed", help="Shuffle the references and seed the simulated operator."
    ),
    trajectory: Path | None = typer.Option(
        None, "--trajectory", help="CSV t,x,y,z the end-effector follows."
    ),
    participant: str = typer.Option(
        "", "--participant", help="Participant id stored in the session."
    ),
    duration: float | None = typer.Option(
        None, "--duration", help="Stop after this many seconds.", min=0.0
    ),
    feedback: bool = typer.Option(
        True, "--feedback/--no-feedback", help="Send the restoring force."
    ),
    realtime: bool | None = typer.Option(
        None,
        "--realtime/--fast",
        help="Pace at the loop rate (default) or run as fast as possible (sim, csv).",
    ),
    units: str = typer.Option("m", "--units", help="Units of a replayed CSV's positions: m or mm."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing session file."),
    viewer: str | None = typer.Option(
        None,
        "--viewer",
        help="The 3D view in Rerun: spawn (native viewer), web (served on 127.0.0.1), or "
        "FILE.rrd (a recording). Needs the viewer extra.",
        show_default=False,
    ),
    robot: str | None = typer.Option(
        None,
        "--robot",
        help="With --viewer: draw this arm at the end-effector (panda or an MJCF file; sim extra).",
    ),
    prior: Path | None = typer.Option(
        None,
        "--prior",
        help="Refine this profile: feel and see it, overwrite it while holding button 2.",
    ),
) -> None:
    """Record a wiggling session: live stiffness, force feedback, live view."""
    if units not in ("m", "mm"):
        raise typer.BadParameter(f"expected m or mm, got {units!r}", param_hint="--units")
    summary = run_record(
        output,
        source,
        params,
        references,
        seed,
        trajectory,
        participant,
        duration,
        feedback,
        realtime,
        units,
        force,
        live_view=True,
        viewer=viewer,
        prior=prior,
        robot=robot,
    )
    print_summary(summary)
    if summary.device_lost:
        fail(f"{summary.stop_reason}; the session {summary.path} is kept")


def run_record(
    output: Path,
    source: str,
    params: Path | None,
    references: Path | None,
    seed: int | None,
    trajectory: Path | None,
    participant: str,
    duration: float | None,
    feedback: bool,
    realtime: bool | None,
    units: str,
    force: bool,
    live_view: bool,
    viewer: str | None = None,
    prior: Path | None = None,
    robot: str | None = None,
) -> RecordSummary:
    """Shared by ``record`` and ``demo``: build everything, run the loop, return its summary."""
    if robot is not None and viewer is None:
        raise typer.BadParameter(
            "the arm is drawn in the viewer: give --viewer too", param_hint="--robot"
        )
    if realtime is False and source == "sim" and duration is None and references is None:
        # Faster than real time, a free demonstration has no end but Ctrl-C: a busy loop
        # filling the disk. Say so before anything is opened.
        raise typer.BadParameter(
            "the simulated operator with --fast never stops on its own: "
            "give --duration SECONDS or --references FILE",
            param_hint="--fast",
        )
    replayed = Path(source[4:]) if source.startswith("csv:") else None
    check_output(output, force, inputs=(replayed, trajectory, params, references, prior))
    # Held while the session is written in place: another `record --force` of the same
    # file is refused instead of truncating the recording in progress.
    with output_lock(output):
        p = load_params(params)
        if source.startswith("openhaptics") and not p.frame_explicit:
            p = p.with_device_frame("touch")
            err.print(
                "--source openhaptics: device frame 'touch' (x_d -> -y, y_d -> z, z_d -> -x: "
                "the stylus moved right, up, toward you moves the marker right, up and toward "
                "you on the screen); set [device] frame to change it",
                highlight=False,
            )
        refs = load_reference_set(references) if references is not None else None
        if refs is not None:
            for w in check_demonstrable(refs, p.method):
                warn(w)
            if seed is not None:
                refs = shuffled(refs, seed)
        traj = load_trajectory(trajectory) if trajectory is not None else None
        try:
            dev = open_source(source, p, seed=0 if seed is None else seed, units=units)
        except SourceSpecError as exc:
            raise typer.BadParameter(str(exc), param_hint="--source") from None
        if realtime is None:
            realtime = True
        if not realtime and not dev.clocked:
            raise typer.BadParameter(
                f"{source} is a live device and cannot run --fast", param_hint="--fast"
            )
        try:
            options = RecordOptions(
                duration_s=duration,
                realtime=realtime,
                feedback=feedback,
                participant=participant,
                seed=-1 if seed is None else seed,
            )
        except ValueError as exc:
            name, _, message = str(exc).partition(": ")
            raise typer.BadParameter(message, param_hint=name) from None
        recorder = Recorder(
            dev, p, output, refs, traj, options, prior=Prior.load(prior) if prior else None
        )
        live_viewer = None
        if viewer is not None:
            try:
                live_viewer = open_viewer(
                    viewer, recorder.trajectory, recorder.ee_m, p, force, robot, refs is not None
                )
            except BaseException:
                dev.stop()
                raise
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        signal.signal(signal.SIGINT, lambda *_: recorder.request_stop("Ctrl-C"))
        signal.signal(signal.SIGTERM, lambda *_: recorder.request_stop("SIGTERM"))
        k_min, k_max = p.method.k_min_n_per_m, p.method.k_max_n_per_m
        on_frame = live_viewer.offer if live_viewer is not None else None
        try:
            if live_view and realtime and out.is_terminal:
                with Live(console=out, refresh_per_second=10, transient=False) as live:
                    summary = recorder.run(
                        lambda s: live.update(render_status(s, k_min, k_max)), on_frame
                    )
            else:
                total = duration * p.method.rate_hz if duration is not None else None
                with progress_bar(f"recording {output.name}") as bar:
                    task = bar.add_task(f"recording {output.name}", total=total)
                    summary = recorder.run(
                        lambda s: bar.update(task, completed=s.samples), on_frame
                    )
        except BaseException:
            if live_viewer is not None:
                live_viewer.abort()
            raise
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if live_viewer is not None:
            live_viewer.close(keep_serving=wait_for_enter if viewer == "web" else None)
            if viewer not in ("spawn", "web"):
                out.print(
                    f"viewer recording: {viewer} (open it with: rerun {viewer})", highlight=False
                )
        return summary


def open_viewer(
    sink: str,
    traj: object,
    ee_m: object,
    p: object,
    force: bool,
    robot: str | None = None,
    trials: bool = False,
) -> object:
    """The live viewer for ``--viewer``: one error line without the viewer extra."""
    from wiggle.viewer.live import LiveViewer

    return LiveViewer.for_recording(
        sink,
        getattr(traj, "t", None),
        getattr(traj, "position", None),
        ee_m,  # type: ignore[arg-type]
        p,
        force=force,
        on_url=lambda url: out.print(f"web viewer: {url}", highlight=False, soft_wrap=True),
        robot=robot,
        trials=trials,
    )


def print_summary(s: RecordSummary) -> None:
    """The short report after a recording."""
    line = f"{s.path}: {s.samples} samples, {s.duration_s:.2f} s"
    if s.trials_total:
        line += f", {s.trials_completed} of {s.trials_total} trials"
    out.print(line, highlight=False)
    out.print(f"stopped: {s.stop_reason}", highlight=False)
    if s.period_p99_error_ms:
        out.print(f"loop period error p99 {s.period_p99_error_ms:.3f} ms", highlight=False)
    if s.device_warnings:
        out.print(
            f"device force errors: {s.device_warnings} (force paused and ramped back; "
            "stored as device_warning events)",
            highlight=False,
        )
    dropped = {k: v for k, v in s.source_counts.items() if v}
    if dropped:
        err.print("source: " + ", ".join(f"{k} {v}" for k, v in dropped.items()), highlight=False)
