"""The controller configuration written beside every bag: what the controller, as it ships,
needs set to execute the bag as the sidecar's model predicts.

One YAML file per bag, ``NAME.controller.yaml`` (inside a ROS 2 bag directory, beside a ROS 1
``.bag`` file), for the bag's layout (:mod:`wiggle.export.layouts`):

``mayr``
    The controller's own block, keyed by its name (the bag's namespace), to merge into its
    configuration (ros1 3c6b616 ``res/config/example_controller.yaml`` l.5-30; master b2a6137
    the same file with ``ros__parameters``, l.7-39): ``update_frequency`` (the rate the filter
    is computed for), ``delta_tau_max`` and ``filtering/pose`` and ``filtering/stiffness``
    set to the share per second ``p`` of the sidecar's filter. The shipped ``p = 0.1`` is a
    9.5 s time constant; its formula (``cartesian_impedance_controller.cpp`` l.37-53):
    ``step = 1 / (κ f + 1)``, ``κ = -1 / ln(1 - p)``, so ``p = 1 - exp(-1 / κ)`` with
    ``κ = (1 / step - 1) / f``.
``icube``
    ``vic.frame.id`` (the frame of the streamed matrices: the base link for
    ``--stiffness-frame base``), ``vic.use_natural_robot_inertia: true`` (with false the
    vanilla impedance rule needs a force/torque sensor and fails every update without one,
    ``vanilla_cartesian_impedance_rule.cpp`` l.130-138, 7d0f2cd; its example setup has none)
    and ``vic.activate_nullspace_control: false`` (not implemented: true fails, l.253-259,
    and its example configuration sets true). With ``export --robot`` the damping is designed
    for that natural inertia.
``franka``
    The ``dynamic_reconfigure`` values of ``cfg/compliance_param.cfg`` (franka_ros develop
    c11f000 l.8-12), for ``rosrun dynamic_reconfigure dynparam load
    NS/dynamic_reconfigure_compliance_param_node FILE`` (the server's node, .cpp l.87-95): one
    isotropic translational stiffness (the median over the profile of the mean principal
    stiffness, within [0, 400] N/m), the rotational one and the null-space stiffness.
``wiggle``
    No controller ships for these topics: the topics, the rotational block and how the
    values are meant to be applied, for a controller of the user's.

Units: SI (N/m, N·m/rad, Hz, N·m); floats are written with a decimal point, as ROS 2
parameter files need for doubles.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wiggle.export.command_filter import CommandFilter

#: A YAML mapping: ``(key, value or nested entries, comment)``, in order.
Entry = tuple[str, Any, str]

#: franka_ros ``compliance_param.cfg`` ranges, N/m and N·m/rad.
FRANKA_TRANSLATIONAL_RANGE = (0.0, 400.0)
FRANKA_NULLSPACE_STIFFNESS = 0.5


@dataclass(frozen=True)
class ControllerConfig:
    """A controller configuration: its YAML text and the values it sets (for the sidecar).

    Attributes
    ----------
    text : the YAML file.
    values : the parameters it sets, flat (``"filtering/stiffness": 0.9999``).
    how : how to use it, one line.
    """

    text: str
    values: dict[str, Any]
    how: str


def mayr_filtering(f: CommandFilter | None) -> float:
    """Mayr's ``filtering/*`` share per second ``p`` that gives the per-tick step of ``f``
    at its ``tick_hz`` (1.0: no filter)."""
    if f is None or f.step >= 1.0:
        return 1.0
    kappa = (1.0 / f.step - 1.0) / f.tick_hz
    return -math.expm1(-1.0 / kappa)


def controller_config(prepared: Any, bag_name: str) -> ControllerConfig:
    """The configuration for the bag ``bag_name`` of ``prepared`` (a
    :class:`~wiggle.export.pipeline.Prepared` for a bag format)."""
    from wiggle.export.layouts import LAYOUTS

    o = prepared.options
    layout = LAYOUTS[o.layout]
    ns = (o.namespace or layout.namespace).strip("/")
    header = [
        f"Controller configuration for the bag {bag_name} (wiggle export, layout {o.layout}, "
        f"ROS {o.ros}).",
        f"Controller: {layout.description}.",
    ]
    if o.layout == "mayr":
        entries, values, how = _mayr(prepared, ns)
    elif o.layout == "icube":
        entries, values, how = _icube(prepared, ns)
    elif o.layout == "franka":
        entries, values, how = _franka(prepared, ns)
    else:
        entries, values, how = _wiggle(prepared, layout)
    lines = [f"# {h}" for h in [*header, how]]
    return ControllerConfig("\n".join([*lines, *_yaml(entries)]) + "\n", values, how)


def _nested(path: str, entries: list[Entry]) -> list[Entry]:
    """``entries`` under the keys of the slash-separated ``path`` (a namespace)."""
    for key in reversed([p for p in path.split("/") if p]):
        entries = [(key, entries, "")]
    return entries


def _mayr(prepared: Any, ns: str) -> tuple[list[Entry], dict[str, Any], str]:
    f = prepared.executed.command_filter if prepared.executed is not None else None
    p = mayr_filtering(f)
    rate = prepared.options.control_rate
    tau = "no filter" if p >= 1.0 else f"tau {f.time_constant_s:.3g} s, the sidecar's model"
    params: list[Entry] = [
        (
            "update_frequency",
            float(rate),
            "Hz, the robot's control loop (a Franka's 1 kHz; export --control-rate for "
            "another): the filters below are per update, computed for this rate",
        ),
        ("delta_tau_max", 1.0, "N m per tick (its default)"),
        (
            "filtering",
            [
                ("pose", p, f"share of a change closed per second: {tau}"),
                ("stiffness", p, "the same, for stiffness and damping"),
                ("nullspace_config", 0.1, "its default"),
                ("wrench", 0.1, "its default"),
            ],
            "",
        ),
    ]
    values = {
        "update_frequency": float(rate),
        "delta_tau_max": 1.0,
        "filtering/pose": p,
        "filtering/stiffness": p,
    }
    kind = "cartesian_impedance_controller/CartesianImpedanceController"
    if prepared.options.ros == 1:
        entries = _nested(ns, [("type", kind, ""), *params])
        how = (
            "Merge into your controller's YAML (joints, end_effector, robot_description stay "
            "yours), load it, spawn the controller, then rosbag play the bag."
        )
    else:
        entries = [
            (
                "controller_manager",
                [("ros__parameters", _nested(ns, [("type", kind, "")]), "")],
                "",
            ),
            *_nested(ns, [("ros__parameters", params, "")]),
        ]
        how = (
            "Pass it with your controller_manager parameters (joints, end_effector stay yours), "
            "spawn the controller, then ros2 bag play the bag."
        )
    return entries, values, how


def _icube(prepared: Any, ns: str) -> tuple[list[Entry], dict[str, Any], str]:
    o = prepared.options
    designed = prepared.damping_model.inertia_series is not None
    # Its example setup has no F/T sensor: without the natural inertia the vanilla rule fails
    # every update and the controller returns an error (7d0f2cd
    # vanilla_cartesian_impedance_rule.cpp l.130-138, cartesian_vic_rule.cpp l.494-520).
    inertia_note = (
        "true: no F/T sensor needed; D was designed for the arm's own inertia (export --robot)"
        if designed
        else "true: no F/T sensor needed (false needs ft_sensor.is_enabled); D assumes the "
        "export's mass model, not the arm's (export --robot designs it for the arm)"
    )
    vic: list[Entry] = []
    values: dict[str, Any] = {
        "vic.use_natural_robot_inertia": True,
        "vic.activate_nullspace_control": False,
    }
    if o.stiffness_frame == "base":
        vic.append(
            (
                "frame",
                [("id", o.frame_id, "the frame of the bag's K, D and M: the base link")],
                "",
            )
        )
        values["vic.frame.id"] = o.frame_id
    vic.append(("use_natural_robot_inertia", True, inertia_note))
    vic.append(
        (
            "activate_nullspace_control",
            False,
            "not implemented: true fails every update (vanilla rule l.253-259); its example "
            "configuration sets true",
        )
    )
    body: list[Entry] = [("vic", vic, "")]
    entries = _nested(ns, [("ros__parameters", body, "")])
    how = "Merge into your controller's parameters before it is configured, then ros2 bag play."
    if o.stiffness_frame == "ee":
        how += (
            " The bag's matrices are in the end-effector frame: keep vic.frame.id equal to "
            "end_effector_frame.frame.id."
        )
    return entries, values, how


def franka_isotropic_stiffness(stiffness: np.ndarray) -> float:
    """The one translational stiffness franka_ros's example controller takes for a profile
    (N, 3, 3) N/m: the median over samples of the mean principal stiffness, in [0, 400]."""
    mean = np.linalg.eigvalsh(stiffness).mean(axis=1)
    lo, hi = FRANKA_TRANSLATIONAL_RANGE
    return float(np.clip(np.median(mean), lo, hi))


def _franka(prepared: Any, ns: str) -> tuple[list[Entry], dict[str, Any], str]:
    k = franka_isotropic_stiffness(prepared.samples.stiffness)
    k_rot = float(prepared.options.rotational_stiffness)
    entries: list[Entry] = [
        ("translational_stiffness", k, "N/m, isotropic: the median of the mean principal K"),
        ("rotational_stiffness", k_rot, "N m/rad"),
        ("nullspace_stiffness", FRANKA_NULLSPACE_STIFFNESS, "its default"),
    ]
    values = {name: value for name, value, _ in entries}
    how = (
        "Load before playing the bag: rosrun dynamic_reconfigure dynparam load "
        f"/{ns}/dynamic_reconfigure_compliance_param_node THIS_FILE"
    )
    return entries, values, how


def _wiggle(prepared: Any, layout: Any) -> tuple[list[Entry], dict[str, Any], str]:
    o = prepared.options
    topics = layout.topics(o.namespace)
    k_rot = float(o.rotational_stiffness)
    d_rot = float(o.damping.rotational_damping(k_rot))
    entries: list[Entry] = [
        (
            "topics",
            [(t.name.rsplit("/", 1)[-1], t.name, t.msgtype) for t in topics],
            "",
        ),
        ("frame_id", o.frame_id, "header.frame_id of the poses; K and D in the same frame"),
        ("rotational_stiffness", k_rot, "N m/rad, the 6x6 matrices' rotational block"),
        ("rotational_damping", d_rot, "N m s/rad"),
        ("apply", "as received, no filter", "what the sidecar's model assumes"),
    ]
    values = {
        "frame_id": o.frame_id,
        "rotational_stiffness": k_rot,
        "rotational_damping": d_rot,
    }
    how = "No controller ships for these topics: what one needs to execute the bag."
    return [("wiggle", entries, "")], values, how


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float | np.floating):
        return repr(float(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    return json.dumps(str(v))  # a JSON string is a YAML double-quoted scalar


def _yaml(entries: list[Entry], indent: int = 0) -> list[str]:
    out = []
    pad = "  " * indent
    for key, value, comment in entries:
        note = f"  # {comment}" if comment else ""
        if isinstance(value, list):
            out.append(f"{pad}{key}:{note}")
            out.extend(_yaml(value, indent + 1))
        else:
            out.append(f"{pad}{key}: {_scalar(value)}{note}")
    return out
