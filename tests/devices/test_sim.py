"""The simulated operator (``--source sim``): protocol, determinism, spectrum, closed loop, trials.

The closed-loop tests drive the operator with the real method (``LiveStiffness``) and score
it by hand: size accuracy by eq. 11, orientation accuracy by eq. 14 with the symmetric
orientation error of DESIGN.md section 5 written out here (D2 for three distinct axes, the
angle between the distinct axes for two equal ones), sharing no code with ``wiggle.study.metrics``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import REPO

from wiggle.devices.base import DeviceSample, OperatorView
from wiggle.devices.sim import OperatorParams, SimulatedOperator
from wiggle.files.parameters import load_params
from wiggle.method.haptics import haptic_stiffness, perturbation_from_device, restoring_force
from wiggle.method.kernel import LiveStiffness
from wiggle.params import DeviceParams, Params
from wiggle.study.references import plane_frame

STUDY = REPO / "profiles" / "study-icar2021.toml"
RATE = 100.0
D2 = [np.diag(s) for s in ([1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1])]
OVAL = np.array([0.3, 0.15, 0.08])
OVAL_FRAME = plane_frame("horizontal", 45.0)


# --------------------------------------------------------------------------------------
# Scoring by hand (DESIGN.md section 5)
# --------------------------------------------------------------------------------------


def size_accuracy(ref: np.ndarray, com: np.ndarray) -> float:
    """Eq. 11, axes paired by rank, floored at 0."""
    return max(0.0, 100.0 - float(np.mean(np.abs(ref - com) / ref)) * 100.0)


def orientation_error_deg(ref_axes, ref_frame, com_frame) -> float:
    """Symmetric orientation error: D2 for distinct axes, the distinct axes' angle otherwise."""
    a = ref_axes
    eq01 = abs(a[0] - a[1]) <= 1e-6 * a[0]
    eq12 = abs(a[1] - a[2]) <= 1e-6 * a[1]
    if eq01 and eq12:
        return 0.0
    if eq01 or eq12:
        i = 2 if eq01 else 0
        return math.degrees(math.acos(min(1.0, abs(float(ref_frame[:, i] @ com_frame[:, i])))))
    cos = [(np.trace(ref_frame.T @ com_frame @ s) - 1.0) / 2.0 for s in D2]
    return math.degrees(math.acos(float(np.clip(max(cos), -1.0, 1.0))))


def orientation_accuracy(alpha_deg: float) -> float:
    """Eq. 14, floored at 0."""
    return max(0.0, 100.0 - alpha_deg / 90.0 * 100.0)


# --------------------------------------------------------------------------------------
# Driving the operator
# --------------------------------------------------------------------------------------


def view(
    t,
    ref_axes=None,
    ref_frame=None,
    com_axes=None,
    com_frame=None,
    s=None,
    o=None,
    valid=True,
    trial=0,
):
    """An OperatorView with a fixed commanded ellipsoid unless given (open-loop tests)."""
    return OperatorView(
        t=t,
        reference_axes=ref_axes,
        reference_frame=ref_frame,
        commanded_axes=np.array([0.08, 0.08, 0.08]) if com_axes is None else com_axes,
        commanded_frame=np.eye(3) if com_frame is None else com_frame,
        size_accuracy=s,
        orientation_accuracy=o,
        valid=valid,
        trial=trial,
    )


def closed_loop(sim: SimulatedOperator, params: Params, ref_axes, ref_frame, duration_s: float):
    """Run the live loop (read -> method -> force -> view) like the recorder does.

    Returns (t, size accuracy, orientation error deg, buttons, commanded axes), NaN while
    the window warms up.
    """
    live = LiveStiffness(params.method.window_samples(), params.method)
    rotation = params.device.rotation
    n = round(duration_s * RATE)
    out_t, out_s, out_o, out_b, out_axes = [], [], [], [], []
    for k in range(n):
        t = k / RATE
        sample = sim.read(t)
        p = perturbation_from_device(sample.position[None], params.device)[0]
        live_k = live.push(p)
        force = restoring_force(
            haptic_stiffness(live_k.stiffness, params.method, params.haptic),
            sample.position,
            rotation,
            params.haptic.force_limit_n,
        )
        sim.send_force(force)
        s = o = None
        alpha = math.nan
        if live_k.valid:
            s = size_accuracy(ref_axes, live_k.axes)
            alpha = orientation_error_deg(ref_axes, ref_frame, live_k.frame)
            o = orientation_accuracy(alpha)
        sim.observe(
            view(t, ref_axes, ref_frame, live_k.axes, live_k.frame, s, o, bool(live_k.valid))
        )
        out_t.append(t)
        out_s.append(math.nan if s is None else s)
        out_o.append(alpha)
        out_b.append(sample.buttons)
        out_axes.append(live_k.axes)
    return (
        np.array(out_t),
        np.array(out_s),
        np.array(out_o),
        np.array(out_b),
        np.array(out_axes),
    )


def free_run(sim: SimulatedOperator, duration_s: float, views: bool = False) -> np.ndarray:
    """(N, 3) device deviations of a free demonstration (no reference)."""
    out = []
    for k in range(round(duration_s * RATE)):
        t = k / RATE
        out.append(sim.read(t).position)
        if views:
            sim.observe(view(t))
    return np.array(out)


@pytest.fixture(scope="module")
def study() -> Params:
    return load_params(STUDY)


# --------------------------------------------------------------------------------------
# Protocol and determinism
# --------------------------------------------------------------------------------------


def test_protocol_surface():
    sim = SimulatedOperator(DeviceParams(), seed=3)
    assert sim.name == "sim" and sim.clocked is True
    info = sim.device_info()
    assert info["model"] == "simulated operator" and info["seed"] == 3
    sim.start()
    s0 = sim.read(0.0)
    assert isinstance(s0, DeviceSample) and s0.position.shape == (3,) and s0.buttons == 0
    s1 = sim.read(0.01)
    assert s1.seq > s0.seq and s1.t_device == 0.01
    assert sim.read(0.01) is s1  # the same loop time gives the same sample
    with pytest.raises(ValueError, match="after"):
        sim.read(0.005)
    sim.send_force(np.array([np.nan, 0.0, 0.0]))  # a bad force is dropped, not propagated
    assert np.all(np.isfinite(sim.read(0.02).position))
    sim.stop()
    sim.stop()


def test_parameters_are_frozen_and_skill_varies():
    p = OperatorParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.timeout_s = 1.0  # type: ignore[misc]
    assert 1.0 <= p.freq_min_hz < p.freq_max_hz <= 3.0
    skills = [SimulatedOperator(DeviceParams(), seed=s).skill for s in range(6)]
    assert len({sk.level for sk in skills}) == 6
    assert len({sk.noise_fraction for sk in skills}) == 6
    assert len({sk.misalignment_deg for sk in skills}) == 6
    assert len({sk.size_gain_i_per_s for sk in skills}) == 6
    for sk in skills:
        assert all(1.0 <= f <= 3.0 for f in sk.freq_centres_hz)


def test_deterministic_by_seed(study):
    def run(seed: int) -> np.ndarray:
        sim = SimulatedOperator.from_params(study, seed=seed)
        _, s, _, b, axes = closed_loop(sim, study, OVAL, OVAL_FRAME, 3.0)
        return np.column_stack([np.nan_to_num(s), b, axes])

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# --------------------------------------------------------------------------------------
# How the person moves
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 5])
def test_free_run_spectrum_is_in_the_1_to_3_hz_band(seed):
    sim = SimulatedOperator(DeviceParams(), seed=seed)
    d = free_run(sim, 20.0)
    x = d - d.mean(axis=0)
    power = (np.abs(np.fft.rfft(x, axis=0)) ** 2).sum(axis=1)
    f = np.fft.rfftfreq(len(x), 1.0 / RATE)
    band = (f >= 1.0) & (f <= 3.0)
    assert power[band].sum() / power[1:].sum() > 0.9
    # a real wiggle, not tremor: several mm of device motion on every axis
    assert np.all(x[300:].std(axis=0) > 0.003)


def test_free_demonstration_never_presses():
    sim = SimulatedOperator(DeviceParams(), seed=2, params=OperatorParams(timeout_s=5.0))
    buttons = []
    for k in range(round(25.0 * RATE)):  # five times the timeout
        t = k / RATE
        buttons.append(sim.read(t).buttons)
        sim.observe(view(t, s=100.0, o=100.0))
    assert max(buttons) == 0 and sim.presses == []


def test_free_ellipsoid_varies_slowly():
    sim = SimulatedOperator(DeviceParams(), seed=4)
    d = free_run(sim, 40.0, views=True)
    cov = [np.cov(d[i : i + 200].T) for i in range(200, len(d) - 200, 400)]
    sig = np.array([np.sqrt(np.linalg.eigvalsh(c))[::-1] for c in cov])
    # the shape changes between windows seconds apart
    assert np.ptp(sig[:, 0] / sig[:, 2]) > 0.2


def test_device_deviation_is_marker_deviation_over_scale_in_the_device_frame():
    quiet = OperatorParams(tremor_std_m=0.0, hand_stiffness_n_per_m=math.inf)
    identity = DeviceParams("identity", 5.0)
    touch = DeviceParams("touch", 12.0)
    a = free_run(SimulatedOperator(identity, seed=8, params=quiet), 4.0)
    b = free_run(SimulatedOperator(touch, seed=8, params=quiet), 4.0)
    np.testing.assert_allclose(
        perturbation_from_device(a, identity), perturbation_from_device(b, touch), atol=1e-12
    )
    assert np.abs(a).max() > 0.01  # it did move


def test_force_pushes_the_hand_by_force_over_hand_stiffness():
    params = OperatorParams(hand_stiffness_n_per_m=250.0)
    a = SimulatedOperator(DeviceParams(), seed=6, params=params)
    b = SimulatedOperator(DeviceParams(), seed=6, params=params)
    f = np.array([0.5, -0.25, 0.0])
    for k in range(200):
        t = k / RATE
        b.send_force(f)
        np.testing.assert_allclose(b.read(t).position - a.read(t).position, f / 250.0, atol=1e-15)


def test_short_axes_are_held_still(study):
    """A cigar: the person wiggles the long axis only; the short ones stay at sigma_min."""
    sim = SimulatedOperator.from_params(study, seed=1)
    cigar = np.array([0.3, 0.08, 0.08])
    _, _, _, _, axes = closed_loop(sim, study, cigar, plane_frame("vertical", 90.0), 8.0)
    late = axes[400:]
    assert np.all(late[:, 1:] == study.method.sigma_min_m)
    assert np.median(late[:, 0]) > 0.2


# --------------------------------------------------------------------------------------
# Closed loop against a reference, with the real method
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 3, 8])
def test_closed_loop_converges_and_presses_done(study, seed):
    sim = SimulatedOperator.from_params(study, seed=seed)
    t, s, alpha, buttons, _ = closed_loop(sim, study, OVAL, OVAL_FRAME, 15.0)
    valid = ~np.isnan(s)
    first = np.argmax(valid)
    assert s[first] < 80.0  # it starts far off: the window is still full of the first second
    late = t >= 5.0
    assert np.median(s[late]) > 80.0
    assert np.median(alpha[late]) < 15.0
    # it pressed "done" (a single rising edge of bit 0) because the accuracy was reached
    edges = np.flatnonzero((buttons[1:] & 1) & ~(buttons[:-1] & 1)) + 1
    assert len(edges) == 1 and [p.reason for p in sim.presses] == ["accuracy"]
    i = edges[0]
    assert t[i] < 15.0
    assert s[i] > 80.0 and alpha[i] < 20.0
    down = np.flatnonzero(buttons & 1)
    assert 0.05 <= len(down) / RATE <= 0.15


def test_closed_loop_learns_sigma_min_without_method_params(study):
    """As ``open_source`` builds it (device parameters only): the display shows sigma_min."""
    sim = SimulatedOperator(study.device, seed=2)
    cigar = np.array([0.25, study.method.sigma_min_m, study.method.sigma_min_m])
    t, s, alpha, buttons, axes = closed_loop(sim, study, cigar, plane_frame("horizontal", 135), 12)
    assert [p.reason for p in sim.presses] == ["accuracy"] and buttons.max() == 1
    assert np.median(s[t >= 5.0]) > 85.0
    assert np.median(alpha[t >= 5.0]) < 10.0
    assert np.all(axes[t >= 5.0][:, 1:] == study.method.sigma_min_m)


# --------------------------------------------------------------------------------------
# Trials: reaction time, hold, timeout
# --------------------------------------------------------------------------------------


def test_press_after_reaction_and_hold_with_accurate_views():
    p = OperatorParams(reaction_time_s=0.4, hold_time_s=0.5, perception_delay_s=0.2)
    sim = SimulatedOperator(DeviceParams(), seed=1, params=p)
    buttons = []
    for k in range(300):
        t = k / RATE
        buttons.append(sim.read(t).buttons)
        sim.observe(view(t, OVAL, OVAL_FRAME, s=95.0, o=95.0))
    b = np.array(buttons)
    first = int(np.argmax(b & 1))
    # noticed at 0.4 s (the view of 0.2 s ago already reads 95 %), held for 0.5 s
    assert first / RATE == pytest.approx(0.9, abs=0.011)
    assert np.count_nonzero(b & 1) == round(p.press_duration_s * RATE)
    assert [x.reason for x in sim.presses] == ["accuracy"]


def test_no_press_while_the_window_warms_up_or_accuracy_is_low():
    sim = SimulatedOperator(DeviceParams(), seed=1, params=OperatorParams(timeout_s=1e9))
    for k in range(500):
        t = k / RATE
        assert sim.read(t).buttons == 0
        warm = t < 2.5
        sim.observe(view(t, OVAL, OVAL_FRAME, s=95.0, o=95.0 if warm else 89.0, valid=not warm))
    assert sim.presses == []


def test_trial_timeout_press():
    p = OperatorParams(timeout_s=3.0, size_threshold_pct=100.0, orientation_threshold_pct=100.0)
    sim = SimulatedOperator(DeviceParams(), seed=9, params=p)
    b = []
    for k in range(600):
        t = k / RATE
        b.append(sim.read(t).buttons)
        trial = 0 if not sim.presses else 1  # the "recorder" moves on after the press
        sim.observe(view(t, OVAL, OVAL_FRAME, s=99.0, o=99.0, trial=trial))
    b = np.array(b)
    edges = np.flatnonzero((b[1:] & 1) & ~(b[:-1] & 1)) + 1
    assert [x.reason for x in sim.presses] == ["timeout"]  # the second trial has not timed out
    assert edges.tolist() == [300]
    assert sim.presses[0].trial == 0


def test_reaction_delay_after_a_reference_change():
    """Two identical people; one is shown a new reference at t0: nothing differs until it reacts."""
    p = OperatorParams()
    a = SimulatedOperator(DeviceParams(), seed=4, params=p)
    b = SimulatedOperator(DeviceParams(), seed=4, params=p)
    other = np.array([0.25, 0.2, 0.08])
    other_frame = plane_frame("vertical", 90.0)
    t0 = 3.0
    da, db, tt = [], [], []
    for k in range(500):
        t = k / RATE
        da.append(a.read(t).position)
        db.append(b.read(t).position)
        tt.append(t)
        a.observe(view(t, OVAL, OVAL_FRAME, trial=0))
        if t < t0:
            b.observe(view(t, OVAL, OVAL_FRAME, trial=0))
        else:
            b.observe(view(t, other, other_frame, trial=1))
    diff = np.linalg.norm(np.array(da) - np.array(db), axis=1)
    tt = np.array(tt)
    react = t0 + p.reaction_time_s
    assert np.all(diff[tt < react - 1e-9] == 0.0)
    assert diff[(tt > react) & (tt < react + 0.5)].max() > 1e-3
    # and at the very start the person is idle for a reaction time (tremor only)
    d = np.array(da)
    assert np.abs(d[tt < p.reaction_time_s - 1e-9]).max() < 10 * p.tremor_std_m
