"""Controller targets: the stiffness bounds, rates and command filters of the controllers a
profile is sent to, each figure with the file it comes from.

Units: translational stiffness N/m, rotational stiffness N·m/rad, rates Hz. ``None`` means
"no bound / no fixed rate stated by the source". Every target also checks the profile's own
``[K_min, K_max]``; ``generic`` has no bounds of its own.

Which path each figure bounds matters on a Franka: ``franka`` is the torque-controlled
example controller of franka_ros / franka_ros2 that a profile can be streamed to (its
``equilibrium_pose``; stiffness isotropic through dynamic_reconfigure or per axis through
franka_ros2's service); ``franka-internal`` is libfranka's internal Cartesian impedance
(``Robot::setCartesianImpedance``, in the stiffness frame ``setK`` sets relative to the
end-effector), a *command* that must not be sent from a control loop: one constant K per
motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wiggle.export.command_filter import CommandFilter


@dataclass(frozen=True)
class Target:
    """One controller family.

    Attributes
    ----------
    name : the ``--target`` value.
    description : what is driven.
    k_min_n_per_m, k_max_n_per_m : translational stiffness bounds per principal axis, N/m
        (``None``: not bounded by the target; the parameters' bounds always apply).
    k_rot_min, k_rot_max : rotational stiffness bounds, N·m/rad.
    damping_ratio_min, damping_ratio_max : accepted damping ratios (KUKA takes ζ, not D).
    rate_hz : the controller's usual update rate, Hz (``None``: set by the application).
    diagonal_only : the controller takes per-axis stiffness only.
    constant_only : the controller takes one K per motion (it cannot be updated during one).
    stiffness_frame : the frame the controller's per-axis values are expressed in.
    command_filter : how the controller smooths a new K and D (None: applied as sent).
    sources : where each figure comes from (repository, file, commit).
    initial_stiffness_n_per_m : the translational stiffness the controller holds when it
        starts, before any command (isotropic, N/m; None: not stated, or not filtered).
    initial_damping_n_s_per_m : its damping then, N·s/m (isotropic).
    initial_source : where the initial state is stated.
    full_damping : the controller takes a full 6x6 damping D₆ (translation-rotation blocks):
        with ``export --robot`` it gets one designed on the arm's Λ₆
        (:func:`wiggle.export.damping.damping_6x6`) beside the 3x3 D.
    """

    name: str
    description: str
    k_min_n_per_m: float | None = None
    k_max_n_per_m: float | None = None
    k_rot_min: float | None = None
    k_rot_max: float | None = None
    damping_ratio_min: float | None = None
    damping_ratio_max: float | None = None
    rate_hz: float | None = None
    diagonal_only: bool = False
    constant_only: bool = False
    stiffness_frame: str = "base"
    command_filter: CommandFilter | None = None
    sources: tuple[str, ...] = ()
    initial_stiffness_n_per_m: float | None = None
    initial_damping_n_s_per_m: float | None = None
    initial_source: str = ""
    full_damping: bool = False

    def as_dict(self) -> dict[str, object]:
        """Plain data for the sidecar."""
        return {
            "name": self.name,
            "description": self.description,
            "stiffness_bounds_n_per_m": [self.k_min_n_per_m, self.k_max_n_per_m],
            "rotational_stiffness_bounds_nm_per_rad": [self.k_rot_min, self.k_rot_max],
            "damping_ratio_bounds": [self.damping_ratio_min, self.damping_ratio_max],
            "rate_hz": self.rate_hz,
            "diagonal_only": self.diagonal_only,
            "constant_only": self.constant_only,
            "stiffness_frame": self.stiffness_frame,
            "command_filter": None
            if self.command_filter is None
            else self.command_filter.as_dict(),
            "sources": list(self.sources),
            "initial_state": None
            if self.initial_stiffness_n_per_m is None
            else {
                "stiffness_n_per_m": self.initial_stiffness_n_per_m,
                "damping_n_s_per_m": self.initial_damping_n_s_per_m,
                "source": self.initial_source,
            },
        }


FRANKA_EXAMPLE_FILTER = CommandFilter(
    0.005,
    1000.0,
    "franka_ros cartesian_impedance_example_controller.h l.44 filter_params_ = 0.005 per 1 kHz "
    "tick, on stiffness, damping and pose separately (.cpp l.188-199)",
)

#: Mayr's filter as the controller configuration beside a bag sets it (``filtering/stiffness``
#: and ``filtering/pose``): the shipped 0.1 per second is a 9.5 s time constant, under which a
#: profile of seconds is barely executed. Its formula caps the share at 0.999999 per second
#: (``filterStep``), so τ cannot go below about 0.072 s (:func:`mayr_min_time_constant_s`).
MAYR_FILTER_TIME_CONSTANT_S = 0.1
#: The rate Mayr's controller is updated at on a Franka: the robot's 1 kHz control loop (the
#: controller manager calls ``update()`` each tick). Its filters are per update, computed for
#: the configured ``update_frequency`` (ros1 3c6b616 ros.cpp l.173 reads it, default 500;
#: the core's ``filterStep`` l.49-53 uses it, not the measured period, ros.cpp l.225), so the
#: configuration written beside a bag sets it to the loop's rate, not the bag's. ROS 2 bounds
#: it to [200, 1000] Hz (master b2a6137 src/cartesian_impedance_controller_parameters.yaml
#: l.13-18).
MAYR_UPDATE_HZ = 1000.0
MAYR_UPDATE_RANGE_HZ = (200.0, 1000.0)


def mayr_filter(update_hz: float = MAYR_UPDATE_HZ) -> CommandFilter:
    """Mayr's filter at ``update_hz`` with the configuration's time constant."""
    return CommandFilter.from_time_constant(
        MAYR_FILTER_TIME_CONSTANT_S,
        update_hz,
        "matthias-mayr/Cartesian-Impedance-Controller filtering/stiffness and filtering/pose "
        f"as the controller configuration written beside the bag sets them (tau 0.1 s at "
        f"update_frequency {update_hz:g} Hz, the robot's control rate; the shipped 0.1/s is "
        "tau 9.49 s, ros1 3c6b616 ros.cpp l.172-177); cartesian_impedance_controller.cpp "
        "l.37-53 the filter",
    )


def mayr_min_time_constant_s(update_hz: float = MAYR_UPDATE_HZ) -> float:
    """Mayr's shortest filter time constant at ``update_hz``, s: its filterStep takes
    min(p, 0.999999), so kappa >= -1 / ln(1e-6), the largest step per update
    1 / (kappa f + 1), and the shortest time constant -1 / (f ln(1 - step)) (about 0.0729 s at
    1 kHz; slightly more than kappa, by half an update)."""
    kappa_min = -1.0 / math.log(1.0 - 0.999999)
    return -1.0 / (update_hz * math.log1p(-1.0 / (kappa_min * update_hz + 1.0)))


MAYR_FILTER = mayr_filter()
MAYR_MIN_TIME_CONSTANT_S = mayr_min_time_constant_s()

TARGETS: dict[str, Target] = {
    "generic": Target(
        name="generic",
        description="any impedance controller; bounds are the profile's own [K_min, K_max]",
        sources=("the profile's stored parameters, method.k_min_n_per_m / k_max_n_per_m",),
        full_damping=True,
    ),
    "franka": Target(
        name="franka",
        description="franka_ros / franka_ros2 cartesian_impedance_example_controller "
        "(torque control at 1 kHz; the equilibrium pose is streamed, the stiffness is not)",
        k_min_n_per_m=0.0,
        k_max_n_per_m=400.0,
        k_rot_min=0.0,
        k_rot_max=30.0,
        rate_hz=1000.0,
        diagonal_only=True,
        command_filter=FRANKA_EXAMPLE_FILTER,
        sources=(
            "frankaemika/franka_ros develop c11f000 franka_example_controllers/cfg/"
            "compliance_param.cfg: translational_stiffness [0, 400] N/m, rotational_stiffness "
            "[0, 30] Nm/rad (isotropic; [0, 100] before 397ff37, 2018)",
            "frankarobotics/franka_ros2 jazzy v3.4.0 fr3/cartesian_impedance_example_controller"
            ".cpp: ~/set_cartesian_stiffness (per axis, no bounds but >= 0), filter 0.005",
            "Franka Control Interface documentation: torque control loop at 1 kHz",
        ),
    ),
    "franka-internal": Target(
        name="franka-internal",
        description="libfranka's internal Cartesian impedance (Robot::setCartesianImpedance): "
        "one constant K per motion, per axis in the stiffness frame set by Robot::setK",
        k_min_n_per_m=10.0,
        k_max_n_per_m=3000.0,
        k_rot_min=1.0,
        k_rot_max=300.0,
        diagonal_only=True,
        constant_only=True,
        stiffness_frame="stiffness frame K (Robot::setK: EE_T_K, relative to the end-effector)",
        sources=(
            "frankaemika/libfranka main 155ddac include/franka/robot.h l.557-572, "
            "setCartesianImpedance: x, y, z [10, 3000] N/m, R, P, Y [1, 300] Nm/rad, in the "
            "stiffness frame; l.590-602 setK; l.451-456: commands 'should therefore not be "
            "called from within control or motion generator loops'",
        ),
    ),
    "kuka": Target(
        name="kuka",
        description="KUKA LBR iiwa, Sunrise.OS CartesianImpedanceControlMode (per axis)",
        k_min_n_per_m=0.0,
        k_max_n_per_m=5000.0,
        k_rot_min=0.0,
        k_rot_max=300.0,
        damping_ratio_min=0.1,
        damping_ratio_max=1.0,
        rate_hz=None,
        diagonal_only=True,
        sources=(
            "KUKA Sunrise.OS CartesianImpedanceControlMode (parametrize(CartDOF.X/Y/Z/A/B/C)."
            "setStiffness / setDamping: one value per Cartesian axis): translational "
            "[0, 5000] N/m, rotational [0, 300] Nm/rad, damping ratio [0.1, 1.0]; the same "
            "ranges are enforced by libiiwa's set_cartesian_stiffness / set_cartesian_damping",
            "no fixed rate: impedance settings change at run time through Sunrise "
            "SmartServo (soft real time) or an FRI overlay",
        ),
    ),
    "fzi": Target(
        name="fzi",
        description="FZI cartesian_controllers, cartesian_compliance_controller: a diagonal "
        "stiffness w.r.t. compliance_ref_link",
        k_min_n_per_m=100.0,
        k_max_n_per_m=5000.0,
        k_rot_min=5.0,
        k_rot_max=200.0,
        rate_hz=100.0,
        diagonal_only=True,
        stiffness_frame="compliance_ref_link (usually a moving link such as tool0: "
        "--stiffness-frame ee)",
        sources=(
            "fzi-forschungszentrum-informatik/cartesian_controllers ros1 841be1b "
            "cartesian_compliance_controller/cfg/ComplianceController.cfg: trans_x/y/z "
            "[100, 5000] N/m, rot_x/y/z [5, 200] Nm/rad (the ROS 2 parameters declare no range)",
            "cartesian_compliance_controller.hpp l.149-161: the diagonal is expressed in "
            "compliance_ref_link and rotated into the base link each cycle (displayInBaseLink)",
            "cartesian_controller_simulation config: update_rate 100 Hz (real set-ups run at "
            "their ros2_control update_rate)",
        ),
    ),
    "mayr": Target(
        name="mayr",
        description="matthias-mayr/Cartesian-Impedance-Controller: per-axis stiffness in the "
        "root frame, damping factors, first-order filtering",
        k_min_n_per_m=0.0,
        k_max_n_per_m=1500.0,
        k_rot_min=0.0,
        k_rot_max=100.0,
        rate_hz=MAYR_UPDATE_HZ,
        diagonal_only=True,
        command_filter=MAYR_FILTER,
        initial_stiffness_n_per_m=200.0,
        initial_damping_n_s_per_m=2.0 * math.sqrt(200.0),
        initial_source="matthias-mayr/Cartesian-Impedance-Controller ros1 3c6b616 "
        "src/cartesian_impedance_controller.cpp l.82-88: setStiffness(200, 200, 200, 20, 20, "
        "20) at construction, damping factors 1 (D = 2 sqrt(K), l.180-190); master b2a6137 "
        "parameters stiffness.translation.* default 200",
        sources=(
            "matthias-mayr/Cartesian-Impedance-Controller ros1 3c6b616 include/"
            "cartesian_impedance_controller/cartesian_impedance_controller_ros.h l.299-307: "
            "hard limits on input, translation [0, 1500] N/m, rotation [0, 100] Nm/rad "
            "(ROS 2 master b2a6137 parameters: [0, 2000] / [0, 300], topics unbounded)",
            "ros.cpp l.172-177: update_frequency (default 500 Hz; set to the robot's 1 kHz "
            "control rate beside the bag), filtering/stiffness and /pose as the controller "
            "configuration beside the bag sets them (tau 0.1 s)",
        ),
    ),
    "icube": Target(
        name="icube",
        description="ICube-Robotics cartesian_vic_controller: full 6x6 stiffness, damping and "
        "inertia per message, applied as received",
        rate_hz=None,
        stiffness_frame="vic.frame.id (the base, or the end-effector: --stiffness-frame ee)",
        sources=(
            "ICube-Robotics/cartesian_controllers_ros2 7d0f2cd cartesian_vic_controller/src/"
            "utils.cpp l.46-67 (36 values, row-major), cartesian_vic_rule.cpp l.305-355 "
            "(point 0 only), l.725-729 (matrices rotated from vic.frame.id to the base)",
            "streamed values are not range-checked; the parameters' stiffness [0, 1000] "
            "bounds the parameters only",
        ),
    ),
}


def get_target(name: str) -> Target:
    """The target called ``name``.

    Raises
    ------
    ValueError
        for an unknown name (the message lists the known ones).
    """
    try:
        return TARGETS[name]
    except KeyError:
        raise ValueError(
            f"unknown target {name!r} (expected one of: {', '.join(TARGETS)})"
        ) from None


def markdown_table() -> str:
    """The targets as a markdown table (for the README), one row per target."""

    def rng(lo: float | None, hi: float | None) -> str:
        if lo is None and hi is None:
            return "—"
        return f"{'' if lo is None else f'{lo:g}'} – {'' if hi is None else f'{hi:g}'}"

    rows = [
        "| target | K (N/m) | K_rot (N·m/rad) | damping ratio | rate (Hz) | diagonal only | command filter | sources |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in TARGETS.values():
        k = (
            "[K_min, K_max] of the profile"
            if t.name == "generic"
            else rng(t.k_min_n_per_m, t.k_max_n_per_m)
        )
        rate = "—" if t.rate_hz is None else f"{t.rate_hz:g}"
        diag = "yes" if t.diagonal_only else "no"
        if t.constant_only:
            diag += ", constant"
        filt = "—" if t.command_filter is None else f"τ = {t.command_filter.time_constant_s:.3g} s"
        rows.append(
            f"| `{t.name}` | {k} | {rng(t.k_rot_min, t.k_rot_max)} | "
            f"{rng(t.damping_ratio_min, t.damping_ratio_max)} | {rate} | {diag} | {filt} | "
            f"{'; '.join(t.sources)} |"
        )
    return "\n".join(rows)
