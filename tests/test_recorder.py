"""The live loop: events, live stiffness equal to ``compute``, feedback, stopping."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from wiggle.compute import compute_profile
from wiggle.devices.base import DeviceLost, DeviceSample
from wiggle.devices.sim import SimulatedOperator
from wiggle.files.parameters import load_params
from wiggle.files.session import read_session
from wiggle.params import Params
from wiggle.recorder import Recorder, RecordOptions
from wiggle.study.references import first_repetitions, icar2021_references

STUDY = "study-icar2021"  # the shipped preset, by name


class ScriptedDevice:
    """A clocked source playing a fixed array of deviations and buttons; records forces."""

    name = "scripted"
    clocked = True

    def __init__(
        self, positions: np.ndarray, buttons: np.ndarray, lose_at: int | None = None
    ) -> None:
        self.positions = positions
        self.buttons = buttons
        self.lose_at = lose_at
        self.forces: list[np.ndarray] = []
        self.k = 0
        self.stopped = 0

    def start(self) -> None:
        pass

    def read(self, t: float) -> DeviceSample:
        if self.lose_at is not None and self.k >= self.lose_at:
            raise DeviceLost("scripted device unplugged")
        i = min(self.k, len(self.positions) - 1)
        self.k += 1
        return DeviceSample(self.positions[i], int(self.buttons[i]), i)

    def send_force(self, force: np.ndarray) -> None:
        self.forces.append(np.array(force))

    def observe(self, view: object) -> None:
        pass

    def stop(self) -> None:
        self.stopped += 1
        self.forces.append(np.zeros(3))

    def device_info(self) -> dict:
        return {"model": "scripted"}

    def finished(self, t: float) -> bool:
        return self.k >= len(self.positions)


def test_live_stiffness_equals_compute(tmp_path):
    params = load_params(STUDY)
    refs = first_repetitions(icar2021_references())
    refs = type(refs)(refs.references[:4], refs.name)
    src = SimulatedOperator.from_params(params, seed=5)
    out = tmp_path / "s.h5"
    summary = Recorder(
        src, params, out, refs, options=RecordOptions(realtime=False, duration_s=60)
    ).run()
    assert summary.samples > 200
    prof = tmp_path / "p.h5"
    compute_profile(out, prof)
    with h5py.File(out, "r") as s, h5py.File(prof, "r") as p:
        live = s["samples/stiffness"][()]
        batch = p["stiffness"][()]
    assert live.shape == batch.shape
    rel = np.abs(live - batch).max() / np.abs(batch).max()
    assert rel < 1e-9


def test_trial_events_follow_rising_edges_of_button_1(tmp_path):
    params = Params()
    n = 400
    buttons = np.zeros(n, dtype=np.uint32)
    buttons[[150, 151, 152]] = 1  # one press held three samples: one edge
    buttons[200] = 2  # button 2 is not "done"
    buttons[260] = 3  # button 1 again (with 2): an edge
    rng = np.random.default_rng(0)
    dev = ScriptedDevice(rng.normal(scale=0.01, size=(n, 3)), buttons)
    refs = icar2021_references(repetitions=1)
    refs = type(refs)(refs.references[:3], refs.name)
    out = tmp_path / "s.h5"
    summary = Recorder(dev, params, out, refs, options=RecordOptions(realtime=False)).run()
    s = read_session(out)
    dt = 1 / params.method.rate_hz
    assert list(s.events.kind) == [
        "trial_start",
        "trial_end",
        "trial_start",
        "trial_end",
        "trial_start",
    ]
    np.testing.assert_allclose(s.events.t, [0, 150 * dt, 150 * dt, 260 * dt, 260 * dt])
    assert list(s.events.trial) == [0, 0, 1, 1, 2]
    assert list(s.events.reference) == [refs.references[i].id for i in (0, 0, 1, 1, 2)]
    assert summary.trials_completed == 2
    assert s.info.complete


def test_all_references_done_stops_the_loop(tmp_path):
    n = 300
    buttons = np.zeros(n, dtype=np.uint32)
    buttons[[100, 200]] = 1
    dev = ScriptedDevice(np.zeros((n, 3)), buttons)
    refs = icar2021_references(repetitions=1)
    refs = type(refs)(refs.references[:2], refs.name)
    summary = Recorder(
        dev, Params(), tmp_path / "s.h5", refs, options=RecordOptions(realtime=False)
    ).run()
    assert summary.stop_reason == "all 2 references done"
    assert summary.samples == 201


def test_feedback_force_is_restoring_and_clamped(tmp_path):
    params = Params()
    n = 50
    d = np.tile([0.03, 0.0, 0.0], (n, 1))  # held 3 cm off zero along x
    dev = ScriptedDevice(d, np.zeros(n))
    Recorder(dev, params, tmp_path / "s.h5", options=RecordOptions(realtime=False)).run()
    f = np.array(dev.forces[:n])
    # warm-up K = K_max I -> K_s = K_hd,max I: f = -K_hd,max d, clamped to the limit
    expected = -params.haptic.k_hd_max * 0.03
    assert abs(expected) < params.haptic.force_limit_n
    np.testing.assert_allclose(f[:, 0], expected)
    d_far = np.tile([0.2, 0.0, 0.0], (n, 1))
    dev = ScriptedDevice(d_far, np.zeros(n))
    Recorder(dev, params, tmp_path / "s2.h5", options=RecordOptions(realtime=False)).run()
    f = np.array(dev.forces[:n])
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), params.haptic.force_limit_n)
    assert np.all(f[:, 0] < 0)


def test_no_feedback_sends_zero(tmp_path):
    dev = ScriptedDevice(np.full((30, 3), 0.02), np.zeros(30))
    Recorder(
        dev, Params(), tmp_path / "s.h5", options=RecordOptions(realtime=False, feedback=False)
    ).run()
    assert not np.any(np.array(dev.forces))


def test_device_lost_keeps_the_session_and_sends_zero(tmp_path):
    dev = ScriptedDevice(np.full((500, 3), 0.01), np.zeros(500), lose_at=120)
    out = tmp_path / "s.h5"
    summary = Recorder(dev, Params(), out, options=RecordOptions(realtime=False)).run()
    assert summary.device_lost and "unplugged" in summary.stop_reason
    assert dev.stopped == 1 and not np.any(dev.forces[-1])
    s = read_session(out)
    assert len(s) == 120 and s.info.complete


class HoldingDevice(ScriptedDevice):
    """A live-like source: a new sample per read while ``fresh[k]``, else the last one again
    (same seq), as a UDP bridge or a stalled servo loop looks; lost after the last read."""

    def __init__(self, positions: np.ndarray, fresh: np.ndarray) -> None:
        super().__init__(positions, np.zeros(len(positions), dtype=np.uint32))
        self.fresh = fresh
        self.i = -1

    def read(self, t: float) -> DeviceSample:
        if self.k >= len(self.fresh):
            raise DeviceLost("no packet for 1.0 s")
        if self.fresh[self.k] or self.i < 0:
            self.i += 1
        self.k += 1
        return DeviceSample(self.positions[self.i], 0, self.i)

    def finished(self, t: float) -> bool:
        return False


@pytest.mark.parametrize("flush_interval_s", [0.0, 0.5])
def test_rows_repeating_a_lost_device_are_not_stored(tmp_path, flush_interval_s):
    rng = np.random.default_rng(3)
    n_new, n_held = 260, 100  # 100 held rows: the UDP source's 1 s timeout at 100 Hz
    positions = rng.normal(scale=0.02, size=(n_new, 3))
    fresh = np.ones(n_new + n_held, dtype=bool)
    fresh[120:125] = False  # a short hold mid-stream: those rows stay (the operator felt them)
    fresh[n_new + 5 :] = False  # the last new sample, then only repeats until the loss
    dev = HoldingDevice(positions, fresh)
    options = RecordOptions(realtime=False, flush_interval_s=flush_interval_s)
    lossy = tmp_path / "lossy.h5"
    summary = Recorder(dev, Params(), lossy, options=options).run()
    assert summary.device_lost and "95 rows after it" in summary.stop_reason
    s = read_session(lossy)
    last_fresh = n_new + 5 - 1
    assert len(s) == last_fresh + 1 and summary.samples == len(s)
    assert summary.duration_s == pytest.approx(s.samples.t[-1])
    # What the loop read, row by row: held rows repeat the previous device sample.
    seen = np.cumsum(fresh[: last_fresh + 1]) - 1
    np.testing.assert_array_equal(s.samples.device, positions[seen])

    # The same samples, received without loss: a clocked source that ends after them.
    clean = tmp_path / "clean.h5"
    Recorder(
        ScriptedDevice(positions[seen], np.zeros(len(seen))), Params(), clean, options=options
    ).run()
    compute_profile(lossy, tmp_path / "lossy.profile.h5")
    compute_profile(clean, tmp_path / "clean.profile.h5")
    with (
        h5py.File(tmp_path / "lossy.profile.h5") as a,
        h5py.File(tmp_path / "clean.profile.h5") as b,
    ):
        assert a["stiffness"].shape == b["stiffness"].shape
        np.testing.assert_array_equal(a["stiffness"][()], b["stiffness"][()])
        np.testing.assert_array_equal(a["t"][()], b["t"][()])


def test_request_stop_ends_cleanly(tmp_path):
    src = SimulatedOperator.from_params(Params(), seed=1)
    rec = Recorder(src, Params(), tmp_path / "s.h5", options=RecordOptions(realtime=False))
    seen = []

    def status(s):
        seen.append(s.samples)
        if s.samples >= 300:
            rec.request_stop("test")

    summary = rec.run(status)
    assert summary.stop_reason == "test"
    assert 300 <= summary.samples <= 320
    assert read_session(tmp_path / "s.h5").info.complete


def test_live_device_cannot_run_fast(tmp_path):
    dev = ScriptedDevice(np.zeros((3, 3)), np.zeros(3))
    dev.clocked = False
    with pytest.raises(ValueError, match="live device"):
        Recorder(dev, Params(), tmp_path / "s.h5", options=RecordOptions(realtime=False))


def test_button_held_at_start_is_no_press(tmp_path):
    n = 200
    buttons = np.zeros(n, dtype=np.uint32)
    buttons[:20] = 1  # held when recording starts: no rising edge
    buttons[120] = 1
    dev = ScriptedDevice(np.zeros((n, 3)), buttons)
    refs = icar2021_references(repetitions=1)
    refs = type(refs)(refs.references[:3], refs.name)
    out = tmp_path / "s.h5"
    Recorder(dev, Params(), out, refs, options=RecordOptions(realtime=False)).run()
    s = read_session(out)
    assert list(s.events.kind) == ["trial_start", "trial_end", "trial_start"]
    np.testing.assert_allclose(s.events.t[1], 1.2)


class RampingDevice(ScriptedDevice):
    """A device that ramps its force in over its first 40 readings, as a Touch ramps in at
    the start: it applies only ``gain`` of what it is sent."""

    def force_gain(self) -> float:
        return min(1.0, self.k / 40.0)


def test_the_session_stores_the_force_the_device_applied(tmp_path):
    """While the device ramps its force, the stored force is what it applied (the command
    times its gain), not the command: the row the hand felt."""
    n = 80
    dev = RampingDevice(np.tile([0.03, 0.0, 0.0], (n, 1)), np.zeros(n))
    out = tmp_path / "s.h5"
    Recorder(dev, Params(), out, options=RecordOptions(realtime=False)).run()
    sent = np.array(dev.forces[:n])
    stored = read_session(out).samples.force[:n]
    gain = np.minimum(1.0, np.arange(1, n + 1) / 40.0)  # after the k-th read
    np.testing.assert_allclose(stored, sent * gain[:, None], rtol=1e-12, atol=1e-15)
    assert np.abs(stored[:39, 0]).max() < np.abs(sent[:39, 0]).min()  # less, while it ramps
    np.testing.assert_allclose(stored[40:], sent[40:])  # all of it once ramped in
