"""The JSON sidecar every export writes: what the numbers mean and where they came from.

``OUT.meta.json`` beside a file output; ``OUT/wiggle.meta.json`` inside a bag directory.
Keys: ``format``/``format_version`` (``wiggle-export``, 1), ``encoding``, ``columns`` (CSV),
``units``, ``frame_id``, ``quaternion_order`` (x, y, z, w), ``matrix_order`` (row-major),
``time`` (source and output rates, time scale and its direction, resampling), ``samples``
(kept samples, warm-up), ``damping`` (model and values), ``target`` (bounds with sources),
``checks`` (verdict, margin, best α, each check), ``clamp`` (what changed, or null),
encoding-specific blocks (``diagonal``, ``principal``, ``bag``), ``executed`` (the
command filter, both stability margins, the executed damping ratio), ``orientation``, ``software_version``,
``created``, ``source`` (profile path and sha256, and the session it was computed from).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from wiggle import __version__
from wiggle.export import approach as approach_segment
from wiggle.export.encodings import COLUMNS, with_orientation
from wiggle.export.frames import NEAR_EQUAL_RTOL
from wiggle.export.pipeline import DAMPING_RATIO_RTOL, Prepared
from wiggle.export.resample import HIT_TOL
from wiggle.files.profile import Profile

FORMAT = "wiggle-export"
FORMAT_VERSION = 1
#: At most this many spans are listed per block; the count is always given.
MAX_SPANS = 1000


def sidecar_path(output: Path, encoding: str) -> Path:
    """Where the sidecar of ``output`` goes."""
    from wiggle.export.rosbag import SIDECAR_NAME

    if encoding == "rosbag2":
        return output / SIDECAR_NAME
    return output.with_name(output.name + ".meta.json")


def _spans(spans: tuple) -> dict[str, Any]:
    return {
        "count": len(spans),
        "spans_s": [[s.start_s, s.end_s] for s in spans[:MAX_SPANS]],
    }


def build_sidecar(
    prepared: Prepared, profile: Profile, profile_path: Path, profile_sha256: str, output: Path
) -> dict[str, Any]:
    """The sidecar content for ``prepared`` written to ``output``."""
    o = prepared.options
    s = prepared.samples
    enc = o.format
    units: dict[str, str] = {
        "t": "s",
        "position": "m",
        "stiffness": "N/m",
        "damping": "N s/m",
    }
    if enc in ("rosbag1", "rosbag2"):
        units.update({"rotational_stiffness": "N m/rad", "rotational_damping": "N m s/rad"})
    if prepared.damping6 is not None:
        units["damping_6x6"] = (
            "6x6, translation first, row-major: N s/m, N s/rad (rows 1-3); N m s/m, N m s/rad"
        )
    columns = COLUMNS.get(enc)
    if s.orientation is not None:
        units["orientation"] = "quaternion (x, y, z, w), base frame"
        if columns is not None:
            columns = with_orientation(columns)
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "encoding": enc,
        "output": str(output),
        "columns": columns,
        "units": units,
        "frame_id": o.frame_id,
        "base_frame": "ROS REP-103 (x forward, y left, z up)",
        "stiffness_frame": o.stiffness_frame,
        "stiffness_frame_note": "K and D (and damping_6x6, both blocks) in the base frame"
        if o.stiffness_frame == "base"
        else "K and D (and damping_6x6, both blocks) in the end-effector frame of each "
        "sample's orientation: K_base = R K R^T, R the orientation's rotation matrix",
        "quaternion_order": "x, y, z, w",
        "matrix_order": "row-major",
        "time": {
            "source_rate_hz": prepared.source_rate_hz,
            "output_rate_hz": prepared.output_rate_hz,
            "time_scale": o.time_scale,
            "time_scale_convention": "t_out = time_scale * t_profile (> 1 replays slower)",
            "resampled": o.rate_hz is not None,
            "interpolation": None
            if o.rate_hz is None
            else {
                "stiffness": "log-Euclidean: expm((1-w) logm(K_i) + w logm(K_i+1))",
                "position": "linear",
                "source_samples_hit_exactly": f"grid points within {HIT_TOL:g} periods",
            },
            "t_start_s": float(s.t[0]),
            "t_end_s": float(s.t[-1]),
        },
        "samples": {
            "count": len(s),
            "kept": "valid only (warm-up dropped)"
            if o.valid_only
            else "all (warm-up samples kept: K = K_max I, the robot stays stiff)",
            "warmup_samples": prepared.warmup_samples,
            "copied_from_source": int((s.source_index >= 0).sum()),
        },
        "orientation": {
            "source": "--orientation (constant)"
            if o.orientation is not None
            else ("the profile" if s.orientation is not None else None),
            "note": "the end-effector (equilibrium) orientation, base frame, sign-continuous"
            if s.orientation is not None
            else "unknown: the profile has none, and no --orientation was given",
        },
        "damping": (prepared.damping_model or prepared.options.damping).describe(),
        "target": prepared.target.as_dict(),
        "bounds_checked": [
            {"label": b.label, "lo_n_per_m": b.lo, "hi_n_per_m": b.hi, "source": b.source}
            for b in prepared.bounds
        ],
        "checks": prepared.report.as_dict(),
        "clamp": None if prepared.clamp is None else prepared.clamp.as_dict(),
        "software": "wiggle",
        "software_version": __version__,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "source": {
            "profile": str(profile_path),
            "profile_sha256": profile_sha256,
            "profile_samples": len(profile),
            "session": profile.info.source_file,
            "session_sha256": profile.info.source_sha256,
        },
    }
    share = prepared.offdiag_share
    if enc == "diagonal":
        meta["diagonal"] = {
            "lost_offdiagonal_share_max": float(share.max()),
            "lost_offdiagonal_share_mean": float(share.mean()),
            "principal_axis_offset_deg_max": float(prepared.axis_offset_deg.max(initial=0.0)),
            "accepted_with_diagonal_only": o.diagonal_only,
            "measure": "||K - diag K||_F / ||K||_F per sample",
            "damping": "diag of D computed from diag K",
        }
    if prepared.frames is not None:
        meta["principal"] = {
            "frame": "tracked: the closest proper signed permutation of the eigenvectors "
            "to the previous frame; Procrustes projection where eigenvalues coincide",
            "k_order": "k_i along column i of R (followed through crossings, not sorted)",
            "near_equal_rtol": NEAR_EQUAL_RTOL,
            "near_equal": _spans(prepared.near_equal_spans),
        }
    if prepared.damping_offaxis_share is not None:
        meta["damping"]["per_axis_lost_share_max"] = prepared.damping_offaxis_share
    if prepared.executed is not None:
        ex = prepared.executed
        meta["executed"] = {
            "what": "the stability check runs on K and D as the controller executes them, "
            "through its command filter; the unfiltered command's margin is kept here",
            "command_filter": ex.command_filter.as_dict(),
            "initial_state": "the first command (the controller is taken to hold the first "
            "sample when playback starts)"
            if prepared.target.initial_stiffness_n_per_m is None
            else {
                "stiffness_n_per_m": prepared.target.initial_stiffness_n_per_m,
                "damping_n_s_per_m": prepared.target.initial_damping_n_s_per_m,
                "what": "the executed K and D start from what the controller holds when it "
                "starts, and follow its filter from there",
                "source": prepared.target.initial_source,
            },
            "margin_executed": prepared.report.margin,
            "margin_commanded": ex.commanded.margin,
            "commanded_stable": ex.commanded.stable,
            "damping_ratio_requested": o.damping.damping_ratio,
            "damping_ratio_executed_min": ex.min_damping_ratio,
            "damping_ratio_low": _spans(ex.low_damping_spans),
            "damping_ratio_rtol": DAMPING_RATIO_RTOL,
        }
    if prepared.approach is not None and o.approach_from is not None:
        a = prepared.approach
        meta["approach"] = {
            "from": o.approach_from.description,
            "from_position_m": list(o.approach_from.position),
            "from_orientation_xyzw": list(o.approach_from.orientation),
            "duration_s": a.duration_s,
            "samples": prepared.approach_samples,
            "distance_m": a.distance_m,
            "turn_rad": a.angle_rad,
            "peak_speed_m_per_s": a.peak_speed_m_per_s,
            "peak_turn_rate_rad_per_s": a.peak_turn_rate_rad_per_s,
            "force_bound_n": a.force_bound_n,
            "stiffness_n_per_m": a.stiffness_n_per_m.tolist(),
            "limits": {
                "speed_m_per_s": approach_segment.MAX_SPEED_M_PER_S,
                "turn_rate_rad_per_s": approach_segment.MAX_TURN_RATE_RAD_PER_S,
                "force_n": approach_segment.MAX_FORCE_N,
            },
            "what": "prepended before the profile's first sample (and its ramp-in): the "
            "equilibrium from where the arm stands to the first pose, a straight line and a "
            "slerp on a minimum-jerk time law, K held at the controller's initial stiffness "
            "(else the first K); the force bound is d_max v_peak + m_max a_peak, the spring "
            "dragging the damper and the mass along, with the damping and inertia this "
            "sidecar states",
        }
    if o.ramp_in_s:
        first = int(np.argmax(prepared.samples.source_index >= 0))
        ramp = prepared.samples.source_index[prepared.approach_samples : first]
        meta["ramp_in"] = {
            "duration_s": o.ramp_in_s,
            "samples": len(ramp),
            "from_stiffness_n_per_m": prepared.target.initial_stiffness_n_per_m,
            "what": "prepended before the profile's first sample, at its first pose: K goes "
            "linearly from the controller's initial stiffness to the profile's first K",
            "source": prepared.target.initial_source,
        }
    if o.hold > 0:
        index = prepared.samples.source_index
        held = len(index) - 1 - int(np.flatnonzero(index >= 0)[-1]) if (index >= 0).any() else 0
        meta["hold"] = {
            "duration_s": o.hold,
            "samples": held,
            "what": "appended after the profile's last sample: its pose and K held, the "
            "reference's twist zero, so a controller that latches the last message ends "
            "standing still",
        }
    if o.ros is not None:
        meta["bag"] = _bag_block(prepared)
    six = meta["damping"].get("damping_6x6")
    if prepared.damping6 is not None and isinstance(six, dict):
        six["rotational_stiffness_nm_per_rad"] = o.rotational_stiffness
    return _plain(meta)


def _bag_block(prepared: Prepared) -> dict[str, Any]:
    from wiggle.export.layouts import LAYOUTS, MAYR_ROS1_FACTOR_BOUNDS, damping_factors
    from wiggle.export.rosbag import BAG_VERSION

    o = prepared.options
    layout = LAYOUTS[o.layout]
    k_rot = o.rotational_stiffness
    block: dict[str, Any] = {
        "ros": o.ros,
        "format": f"rosbag2 version {BAG_VERSION}, sqlite3" if o.ros == 2 else "rosbag 2.0 (ROS 1)",
        "typestore": "ROS2_HUMBLE" if o.ros == 2 else "ROS1_NOETIC",
        "layout": o.layout,
        "controller": layout.description,
        "sources": list(layout.sources),
        "namespace": o.namespace or layout.namespace,
        "topics": [{"name": t.name, "type": t.msgtype} for t in layout.topics(o.namespace)],
        "frame_id": o.frame_id,
        "start_time": o.start_time,
        "stamps": "header.stamp = bag time; the first sample at start_time"
        if o.start_time != "0"
        else "header.stamp = bag time = the profile's own t (from the epoch)",
        "stiffness_frame": o.stiffness_frame,
        "rotational_stiffness_nm_per_rad": k_rot,
        "rotational_damping_nms_per_rad": o.damping.rotational_damping(k_rot),
        "rotational_damping_model": "2 zeta sqrt(k_rot * 1 kg m^2) (unit rotational inertia)",
    }
    if layout.diagonal:
        block["per_axis"] = (
            "the controller takes the diagonal of K in its root frame: the off-diagonal share "
            "is lost (lost_offdiagonal_share_max below)"
        )
        block["lost_offdiagonal_share_max"] = float(prepared.offdiag_share.max())
        block["principal_axis_offset_deg_max"] = float(prepared.axis_offset_deg.max(initial=0.0))
        block["accepted_with_diagonal_only"] = o.diagonal_only
    s = prepared.samples
    if o.layout == "franka":
        from wiggle.export.controller_config import franka_isotropic_stiffness
        from wiggle.export.pipeline import isotropic_loss_share

        k_iso = franka_isotropic_stiffness(s.stiffness)
        share = isotropic_loss_share(s.stiffness, k_iso)
        block["isotropic"] = {
            "stiffness_n_per_m": k_iso,
            "rule": "the controller takes one translational stiffness k I (dynamic_reconfigure); "
            "k = the median over the profile of the mean principal stiffness, within [0, 400]",
            "lost_share_max": float(share.max(initial=0.0)),
            "lost_share_mean": float(share.mean()) if len(share) else 0.0,
            "measure": "||K - k I||_F / ||K||_F per sample",
            "accepted_with_isotropic": o.isotropic,
        }
    if o.layout == "mayr":
        designed = (
            prepared.damping if prepared.damping_designed is None else prepared.damping_designed
        )
        f = damping_factors(s.stiffness, designed)
        lo, hi = MAYR_ROS1_FACTOR_BOUNDS
        block["damping_factors"] = {
            "rule": "D_ii = f_i 2 sqrt(K_ii) (the controller's dampingRule), f_i = D_ii / (2 sqrt(K_ii))",
            "min": float(f.min()),
            "max": float(f.max()),
            "of": "the D designed (damping block); the bag sends what the controller executes",
            "controller_bounds": [lo, hi] if o.ros == 1 else None,
            "sent": "clamped to the controller's bounds (ROS 1 clamps what it receives)"
            if o.ros == 1
            else "as designed (ROS 2's topic takes any)",
            "clamped_samples": int(((f < lo) | (f > hi)).any(axis=1).sum()) if o.ros == 1 else 0,
        }
        series = prepared.damping_model.inertia_series if prepared.damping_model else None
        if series is not None:
            # What Mayr's law executes on this arm: its per-axis D_ii = f_i 2 sqrt(K_ii) from
            # the factors sent (ROS 1 clamps them), on the diagonal K it applies, with the
            # arm's own translational inertia along the path.
            from wiggle.export.damping import least_damped_ratio

            kd = np.diagonal(s.stiffness, axis1=1, axis2=2)
            sent = np.clip(f, 0.001, 2.0) if o.ros == 1 else f
            eye = np.eye(3)
            zeta = least_damped_ratio(
                np.einsum("ni,ij->nij", kd, eye),
                np.einsum("ni,ij->nij", sent * 2.0 * np.sqrt(kd), eye),
                np.asarray(series),
            )
            block["executed_damping_ratio"] = {
                "least_damped_min": float(zeta.min()),
                "least_damped_max": float(zeta.max()),
                "model": "Mayr's law D = diag(f_i 2 sqrt(K_ii)) with the factors the bag sends"
                + (" (clamped to [0.001, 2] as ROS 1 does)" if o.ros == 1 else "")
                + " on the diagonal K it applies, and the arm's translational inertia "
                "Lambda(q(t)) along the path (the damping block names its model): the damping "
                "ratio of the least-damped mode of Lambda x'' + D x' + K x = 0 at each sample "
                "(exact poles; an overdamped mode counts as 1), its range over the path; "
                "translation only, after the filter has settled",
            }
        block["controller_settings"] = (
            "filtering/stiffness and filtering/pose as the controller configuration beside the "
            "bag sets them (controller_config below); their shipped 0.1 closes 10 % of a "
            "change per second, a time constant of 9.5 s"
        )
    if o.layout == "franka":
        eig = np.linalg.eigvalsh(s.stiffness)
        diag = np.diagonal(s.stiffness, axis1=1, axis2=2)
        block["stiffness_not_streamed"] = {
            "statement": "the full, time-varying K cannot reach cartesian_impedance_example_controller: "
            "it takes one isotropic translational and rotational stiffness (dynamic_reconfigure "
            "compliance_param, [0, 400] N/m and [0, 30] Nm/rad) or, in franka_ros2, one per-axis "
            "set through ~/set_cartesian_stiffness; the bag carries the equilibrium pose only",
            "isotropic_translational_n_per_m": {
                "median_of_mean_principal": float(np.median(eig.mean(axis=1))),
                "min_principal": float(eig.min()),
            },
            "per_axis_n_per_m_median": [float(v) for v in np.median(diag, axis=0)],
            "rotational_nm_per_rad": k_rot,
        }
    return block


def _plain(x: Any) -> Any:
    """NumPy scalars to Python ones, non-finite floats to None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x
