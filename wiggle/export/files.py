"""``export_profile``: read a profile, prepare and check it, write one encoding + sidecar.

Every write goes through a temporary name beside the target and a rename, never over an
existing output without ``force`` (the sidecar counts as output too), and nothing at all is
written when a check fails or when ``check_only`` is set.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.export.checks import CheckReport, ExportRefused
from wiggle.export.controller_config import controller_config
from wiggle.export.encodings import (
    COLUMNS,
    CSV_FORMATS,
    diagonal_table,
    insert_orientation,
    matrix_table,
    principal_table,
    profile_arrays,
    with_orientation,
    write_csv,
    write_json,
    write_npz,
)
from wiggle.export.layouts import LAYOUTS, BagSamples, layout_messages, reference_motion
from wiggle.export.pipeline import (
    ExportOptions,
    Prepared,
    check_stamp,
    prepare,
    refusal_hint,
    start_ns,
)
from wiggle.export.rosbag import (
    MessageFactory,
    bag_outputs,
    check_bag_output,
    controller_config_path,
    write_bag,
)
from wiggle.export.sidecar import build_sidecar, sidecar_path
from wiggle.files.output import atomic_output, check_output, refuse_inputs
from wiggle.files.profile import read_profile
from wiggle.files.provenance import file_sha256


@dataclass(frozen=True)
class ExportResult:
    """What an export (or a check-only run) did.

    Attributes
    ----------
    report : the checks (for a source refused early, only the checks that ran).
    prepared : the output samples (None when the source itself was refused).
    output, sidecar : the files written (None when nothing was written).
    """

    report: CheckReport
    prepared: Prepared | None
    output: Path | None
    sidecar: Path | None

    @property
    def written(self) -> bool:
        return self.output is not None


def export_profile(
    profile_path: str | Path,
    output: str | Path | None,
    options: ExportOptions,
    force: bool = False,
    check_only: bool = False,
) -> ExportResult:
    """Export the profile file ``profile_path`` to ``output`` as ``options.format``.

    With ``check_only`` the checks run and nothing is written (``output`` may be None); a
    failed check is then reported in the result, not raised.

    Raises
    ------
    InputError, OutputExistsError
        for an unreadable profile or an existing output without ``force``.
    ExportRefused
        when a check fails (not with ``check_only``).
    """
    profile_path = Path(profile_path)
    out = None if output is None else Path(output)
    if not check_only:
        if out is None:
            raise ValueError("an output path is needed unless check_only")
        written = (
            bag_outputs(out, options.ros)
            if options.ros is not None
            else (out, sidecar_path(out, options.format))
        )
        for path in written:  # a derived name may be an input too
            refuse_inputs(path, (profile_path,))
        if options.ros is not None:
            check_bag_output(out, force, options.ros)
        else:
            check_output(out, force)
            check_output(sidecar_path(out, options.format), force)
    if options.start_time == "now":
        # One moment for the stamps and the sidecar that states them.
        now = _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")
        options = replace(options, start_time=now)
    profile = read_profile(profile_path)
    try:
        prepared = prepare(profile, options)
    except ExportRefused as exc:
        if check_only:
            return ExportResult(exc.report, None, None, None)
        raise
    if check_only:
        return ExportResult(prepared.report, prepared, None, None)
    if not prepared.report.ok:
        raise ExportRefused(
            profile.path, prepared.report, refusal_hint(options.clamp, prepared.report)
        )
    assert out is not None
    first = start_ns(options.start_time)
    if options.ros is not None and first is not None:
        t = prepared.samples.t
        try:
            check_stamp(first + round(float(t[-1] - t[0]) * 1e9), options.ros)
        except ValueError as exc:  # the start fits; the profile's length takes it past
            raise InputError(profile.path, f"{exc} ({t[-1] - t[0]:.3f} s long)") from None
    meta = build_sidecar(prepared, profile, profile_path, file_sha256(profile_path), out)
    side = sidecar_path(out, options.format)
    write_encoded(prepared, out, meta, force)
    return ExportResult(prepared.report, prepared, out, side)


def write_encoded(prepared: Prepared, out: Path, meta: dict, force: bool) -> None:
    """Write ``prepared`` as its encoding to ``out`` and the sidecar ``meta`` beside/inside."""
    o = prepared.options
    s = prepared.samples
    # Written in the stiffness frame (the base unless --stiffness-frame ee).
    k, d = prepared.in_stiffness_frame(s.stiffness), prepared.in_stiffness_frame(prepared.damping)
    if o.ros is not None:
        layout = LAYOUTS[o.layout]
        factory = MessageFactory(o.ros)
        bag = bag_samples(prepared, k, d)
        messages = layout_messages(layout, factory, bag)
        config = controller_config(prepared, out.name)
        meta["bag"]["controller_config"] = {
            "file": controller_config_path(out, o.ros).name,
            "values": config.values,
            "how": config.how,
        }
        write_bag(out, factory, layout.topics(o.namespace), messages, meta, force, config.text)
        return
    side = sidecar_path(out, o.format)
    # the data file is renamed into place last: a sidecar without data is the lesser harm
    q = s.orientation
    with atomic_output(out, force) as tmp_out, atomic_output(side, force) as tmp_side:
        if o.format in CSV_FORMATS:
            if o.format == "matrix":
                rows = matrix_table(s.t, s.position, k, d)
            elif o.format == "diagonal":
                rows = diagonal_table(s.t, s.position, k, d)
            else:
                frames = prepared.frames
                assert frames is not None
                rows = principal_table(
                    s.t, s.position, frames.quaternion, frames.stiffness, frames.per_axis(d)
                )
            columns = COLUMNS[o.format] if q is None else with_orientation(COLUMNS[o.format])
            write_csv(tmp_out, columns, insert_orientation(rows, q))
        else:
            frames = prepared.frames
            assert frames is not None
            arrays = profile_arrays(
                s.t,
                s.position,
                k,
                d,
                frames.quaternion,
                frames.stiffness,
                frames.per_axis(d),
                s.valid,
                s.haptic_stiffness,
            )
            if q is not None:
                arrays["orientation"] = q
            if prepared.damping6 is not None:
                arrays["damping_6x6"] = prepared.in_stiffness_frame(prepared.damping6)
            (write_json if o.format == "json" else write_npz)(tmp_out, arrays, meta)
        tmp_side.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")


def bag_stamps_ns(t: np.ndarray, start_time: str, now_ns: int | None = None) -> np.ndarray:
    """Bag times, ns: the first sample at ``start_time`` (``"0"``: the profile's own times)."""
    t = np.asarray(t, dtype=float)
    start = start_ns(start_time, now_ns)
    if start is None:
        return np.rint(t * 1e9).astype(np.int64)
    return start + np.rint((t - t[0]) * 1e9).astype(np.int64)


def bag_samples(prepared: Prepared, k: np.ndarray, d: np.ndarray) -> BagSamples:
    """What the bag layouts publish, from the checked samples (K, D as written)."""
    o = prepared.options
    s = prepared.samples
    assert s.orientation is not None  # prepare refuses a pose without one
    model = prepared.damping_model or o.damping
    twist = accel = None
    if o.layout == "icube":
        # Its law damps ẋ_ref - ẋ: the reference's own motion, or the damping drags on it.
        twist, accel = reference_motion(s.t, s.position, s.orientation)
        twist[-1] = accel[-1] = 0.0  # the last message is latched: it must stand still
    from wiggle.export.layouts import MAYR_ROS1_FACTOR_BOUNDS

    return BagSamples(
        factor_bounds=MAYR_ROS1_FACTOR_BOUNDS if o.layout == "mayr" and o.ros == 1 else None,
        twist=twist,
        accel=accel,
        stamps_ns=bag_stamps_ns(s.t, o.start_time),
        position=s.position,
        orientation=s.orientation,
        stiffness=k,
        damping=d,
        inertia=model.inertia,
        damping6=None
        if prepared.damping6 is None
        else prepared.in_stiffness_frame(prepared.damping6),
        k_rot=o.rotational_stiffness,
        d_rot=model.rotational_damping(o.rotational_stiffness),
        j_rot=1.0,
        frame_id=o.frame_id,
    )
