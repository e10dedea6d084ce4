"""The ``openhaptics`` source against a compiled stand-in for libHD (tests/devices/stub_hd/hd_stub.c).

The stub is real C with a real 1 kHz servo thread, loaded through real ctypes, and checks
how it is called (handles, frame nesting, one frame per tick, force writes only inside a
frame); every test ends by asserting it counted no violation. Waits poll with generous
deadlines and nothing asserts on timing, so a loaded machine only makes the tests slower.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from wiggle.devices import openhaptics as oh
from wiggle.devices.base import DeviceLost
from wiggle.devices.openhaptics import OpenHapticsSource

STUB_SRC = Path(__file__).parent / "stub_hd" / "hd_stub.c"
DEADLINE_S = 5.0  # generous: only a broken binding should ever get near it

# What the stub reports (hd_stub.c, defaults()).
STUB_START_MM = (12.0, -34.0, 56.0)
STUB_WORKSPACE_MM = (-80.0, -60.0, -35.0, 81.0, 62.0, 43.0)
STUB_MAX_FORCE_N = 3.3
STUB_CONT_FORCE_N = 0.88


def wait_until(cond: Callable[[], bool], timeout_s: float = DEADLINE_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


class Stub:
    """The stub's test-control functions, typed."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        # Same path as the source loads: dlopen returns the same object, same globals.
        lib = ctypes.CDLL(self.path)
        d, i, u, ul = ctypes.c_double, ctypes.c_int, ctypes.c_uint, ctypes.c_ulong
        sigs = {
            "stub_reset": (i, []),
            "stub_set_position": (None, [d, d, d]),
            "stub_set_sine": (None, [d, d]),
            "stub_set_buttons": (None, [i]),
            "stub_set_forces": (None, [d, d]),
            "stub_inject_error": (None, [u, i]),
            "stub_inject_error_at_begin": (None, [u, i]),
            "stub_fail_init": (None, [u, i]),
            "stub_fail_scheduler": (None, [u]),
            "stub_pause_servo": (None, [i]),
            "stub_last_force": (None, [ctypes.POINTER(d)]),
            "stub_force_count": (ul, []),
            "stub_forces_while_disabled": (ul, []),
            "stub_max_force_norm": (d, []),
            "stub_force_norm_at_unschedule": (d, []),
            "stub_violations": (ul, []),
            "stub_ticks": (ul, []),
            "stub_scheduler_running": (i, []),
            "stub_device_initialized": (i, []),
            "stub_force_output_enabled": (i, []),
            "stub_last_priority": (u, []),
            "stub_pending_errors": (i, []),
            "stub_callbacks_active": (i, []),
            "stub_last_violation": (None, [ctypes.c_char_p, i]),
            "stub_call_log": (None, [ctypes.c_char_p, i]),
            "stub_init_name": (None, [ctypes.c_char_p, i]),
            "stub_repeat_error": (None, [u, ul]),
            "stub_set_update_rate": (None, [i]),
            "stub_force_norm_count": (ul, []),
            "stub_force_norms": (i, [ctypes.POINTER(d), i]),
        }
        for name, (res, args) in sigs.items():
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        self.lib = lib

    def __getattr__(self, name: str):
        return getattr(self.lib, "stub_" + name)

    def _text(self, fn) -> str:
        buf = ctypes.create_string_buffer(8192)
        fn(buf, len(buf))
        return buf.value.decode()

    def force(self) -> np.ndarray:
        out = (ctypes.c_double * 3)()
        self.lib.stub_last_force(out)
        return np.array(list(out))

    def log(self) -> list[str]:
        text = self._text(self.lib.stub_call_log)
        return text.split(",") if text else []

    def init_name(self) -> str:
        return self._text(self.lib.stub_init_name)

    def assert_clean(self) -> None:
        """No protocol violation, everything released."""
        assert self.violations() == 0, self._text(self.lib.stub_last_violation)
        assert not self.scheduler_running()
        assert not self.device_initialized()
        assert self.callbacks_active() == 0


@pytest.fixture(scope="session")
def libhd(tmp_path_factory) -> Path:
    """The stub compiled into a libHD.so (skipped only when there is no C compiler)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler to build the libHD stub")
    out = tmp_path_factory.mktemp("stub_hd") / "libHD.so"
    subprocess.run(
        [cc, "-shared", "-fPIC", "-O2", "-Wall", "-o", str(out), str(STUB_SRC), "-lpthread", "-lm"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return out


@pytest.fixture
def stub(libhd) -> Iterator[Stub]:
    s = Stub(libhd)
    assert s.reset(), "a previous test left the stub's scheduler running"
    yield s


@pytest.fixture(params=["c", "python"])
def backend(request) -> str:
    """Both servo callbacks: the compiled one (hd_servo.c) and the ctypes fallback."""
    if request.param == "c" and oh.load_compiled() is None:
        pytest.skip("the compiled servo callback was not built")
    return request.param


@pytest.fixture
def make_source(stub) -> Iterator[Callable[..., OpenHapticsSource]]:
    """``make_source(**kw)`` -> a source on the stub; all stopped, and the stub checked, after."""
    made: list[OpenHapticsSource] = []

    def make(*args, **kw) -> OpenHapticsSource:
        kw.setdefault("library", stub.path)
        src = OpenHapticsSource(*args, **kw)
        made.append(src)
        return src

    yield make
    for src in made:
        src.stop()
    stub.assert_clean()


def read_until(src: OpenHapticsSource, cond, timeout_s: float = DEADLINE_S):
    """The first sample satisfying ``cond`` (polling ``read``), or the last one read."""
    deadline = time.monotonic() + timeout_s
    while True:
        s = src.read(0.0)
        if cond(s) or time.monotonic() > deadline:
            return s
        time.sleep(0.002)


# ---- loading ---------------------------------------------------------------------------


def test_import_and_construction_do_not_load_the_library(libhd):
    code = textwrap.dedent(
        f"""
        import os, sys
        os.environ["WIGGLE_LIBHD"] = {str(libhd)!r}
        def loaded():
            with open("/proc/self/maps") as f:
                return {str(libhd)!r} in f.read()
        import wiggle.devices.openhaptics as oh
        src = oh.OpenHapticsSource()
        src.device_info()
        src.stop()
        assert not loaded(), "libHD loaded before start()"
        src.start()
        assert loaded(), "the check itself does not see the library"
        src.stop()
        print("ok")
        """
    )
    if not Path("/proc/self/maps").exists():
        pytest.skip("needs /proc/self/maps")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
    assert res.stderr == ""  # the library never prints


@pytest.mark.parametrize("how", ["argument", "env", "system"])
def test_missing_library_says_how_to_install(how, monkeypatch, tmp_path):
    missing = str(tmp_path / "nowhere" / "libHD.so")
    monkeypatch.delenv(oh.LIBRARY_ENV, raising=False)
    kw = {}
    if how == "argument":
        kw["library"] = missing
    elif how == "env":
        monkeypatch.setenv(oh.LIBRARY_ENV, missing)
    else:
        monkeypatch.setattr(oh.ctypes.util, "find_library", lambda name: None)
    src = OpenHapticsSource(**kw)
    with pytest.raises(DeviceLost) as exc:
        src.start()
    msg = str(exc.value)
    assert "\n" not in msg
    assert "OpenHaptics" in msg and "WIGGLE_LIBHD" in msg and "libHD.so" in msg
    if how != "system":
        assert missing in msg
    src.stop()  # nothing was started: still fine


def test_library_without_hd_functions(tmp_path):
    # Any shared library that is not libHD: libm is always there.
    libm = oh.ctypes.util.find_library("m")
    if libm is None:
        pytest.skip("no libm to load")
    with pytest.raises(DeviceLost, match="does not export hdInitDevice"):
        OpenHapticsSource(library=libm).start()


def test_env_variable_names_the_library(stub, make_source, monkeypatch):
    monkeypatch.setenv(oh.LIBRARY_ENV, stub.path)
    src = make_source(library=None)
    src.start()
    assert src.device_info()["library"] == stub.path


# ---- names -----------------------------------------------------------------------------


def test_device_names_and_specs(stub, make_source):
    src = make_source()
    assert src.name == "openhaptics:default" and src.clocked is False
    src.start()
    assert stub.init_name() == "(default)"  # HD_DEFAULT_DEVICE, i.e. NULL
    src.stop()
    assert stub.reset()
    named = make_source("Left Touch")
    assert named.name == "openhaptics:Left Touch"
    named.start()
    assert stub.init_name() == "Left Touch"
    assert oh.parse_device("openhaptics") is None
    assert oh.parse_device("openhaptics:default") is None
    assert oh.parse_device("openhaptics:Left Touch") == "Left Touch"
    with pytest.raises(ValueError):
        oh.parse_device("udp:1.2.3.4:5")


# ---- readings --------------------------------------------------------------------------


def test_position_mm_to_m_relative_to_start(stub, make_source):
    src = make_source()
    src.start()
    s = src.read(0.0)
    np.testing.assert_allclose(s.position, 0.0, atol=1e-12)  # zero = position at start
    np.testing.assert_allclose(src.device_info()["zero_position"], np.array(STUB_START_MM) / 1000)

    stub.set_position(22.0, -34.0, 6.0)  # +10 mm x, -50 mm z
    s = read_until(src, lambda s: s.position[0] > 0.005)
    np.testing.assert_allclose(s.position, [0.010, 0.0, -0.050], atol=1e-12)
    assert s.position.shape == (3,) and s.position.dtype == np.float64
    assert math.isnan(s.t_device)


def test_given_zero_in_mm(stub, make_source):
    src = make_source(zero_mm=(2.0, 4.0, 6.0))
    src.start()
    s = src.read(0.0)
    np.testing.assert_allclose(s.position, (np.array(STUB_START_MM) - [2, 4, 6]) / 1000, atol=1e-12)


def test_sine_motion_and_increasing_seq(stub, make_source):
    stub.set_position(0.0, 0.0, 0.0)
    stub.set_sine(20.0, 5.0)  # +-20 mm on x, 5 Hz
    src = make_source(zero_mm=(0.0, 0.0, 0.0))
    src.start()
    xs, seqs = [], []
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline and (len(xs) < 50 or np.ptp(xs) < 0.02):
        s = src.read(0.0)
        xs.append(s.position[0])
        seqs.append(s.seq)
        assert s.position[1] == 0.0 and s.position[2] == 0.0
        time.sleep(0.003)
    assert max(abs(x) for x in xs) <= 0.020 + 1e-12  # 20 mm is 0.020 m, never more
    assert np.ptp(xs) >= 0.02  # and it moves: both half-waves seen
    assert all(b >= a for a, b in itertools.pairwise(seqs)) and seqs[-1] > seqs[0]


def test_buttons(stub, make_source):
    src = make_source()
    src.start()
    assert src.read(0.0).buttons == 0
    for b in (1, 2, 3, 0):
        stub.set_buttons(b)
        assert read_until(src, lambda s, b=b: s.buttons == b).buttons == b


def test_device_info(stub, make_source):
    src = make_source()
    assert src.device_info()["device"] == "default"  # before start: what is known
    src.start()
    info = src.device_info()
    assert info["model"] == "Touch (wiggle stub)"
    assert info["serial_number"] == "STUB-00042"
    assert info["max_force"] == STUB_MAX_FORCE_N
    assert info["max_continuous_force"] == STUB_CONT_FORCE_N
    np.testing.assert_allclose(info["workspace_min"], np.array(STUB_WORKSPACE_MM[:3]) / 1000)
    np.testing.assert_allclose(info["workspace_max"], np.array(STUB_WORKSPACE_MM[3:]) / 1000)
    assert info["units"]["workspace_min"] == "m" and info["units"]["max_force"] == "N"
    json.dumps(info)  # goes into the session's device_info attribute


def test_scheduled_at_max_priority_with_force_output(stub, make_source):
    src = make_source()
    src.start()
    assert stub.last_priority() == oh.HD_MAX_SCHEDULER_PRIORITY == 65535
    assert stub.force_output_enabled()
    assert stub.log() == [
        "hdInitDevice",
        "hdEnable(HD_FORCE_OUTPUT)",
        "hdScheduleAsynchronous",
        "hdStartScheduler",
    ]


# ---- forces ----------------------------------------------------------------------------


def test_force_passed_through_in_newtons(stub, make_source):
    src = make_source()
    src.start()
    f = np.array([0.1, -0.2, 0.3])  # |f| = 0.374 N < 0.88 N
    src.send_force(f)
    assert wait_until(lambda: np.array_equal(stub.force(), f)), stub.force()
    assert stub.forces_while_disabled() == 0
    src.send_force(np.zeros(3))
    assert wait_until(lambda: np.array_equal(stub.force(), np.zeros(3)))


def test_force_clamped_to_continuous_force(stub, make_source):
    src = make_source()
    src.start()
    src.send_force(np.array([3.0, 0.0, -4.0]))  # 5 N, far above the 0.88 N continuous force
    # once ramped in, the clamp holds it at the continuous force
    assert wait_until(lambda: np.linalg.norm(stub.force()) >= STUB_CONT_FORCE_N * (1 - 1e-12))
    f = stub.force()
    assert np.linalg.norm(f) == pytest.approx(STUB_CONT_FORCE_N, rel=1e-12)
    np.testing.assert_allclose(f / np.linalg.norm(f), [0.6, 0.0, -0.8], atol=1e-12)
    assert stub.max_force_norm() <= STUB_CONT_FORCE_N * (1 + 1e-12)
    src.stop()
    assert src.stats.counts["force_clamped"] > 0


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.1, 0.2]])
def test_bad_force_is_refused_and_zeroed(stub, make_source, bad):
    src = make_source()
    src.start()
    src.send_force(np.array([0.2, 0.0, 0.0]))
    assert wait_until(lambda: stub.force()[0] == 0.2)
    with pytest.raises(ValueError):
        src.send_force(np.array(bad))
    assert wait_until(lambda: np.array_equal(stub.force(), np.zeros(3)))
    assert math.isfinite(stub.max_force_norm())


# ---- failures --------------------------------------------------------------------------


def test_init_failure(stub, make_source):
    stub.fail_init(0x0302, 17)  # HD_COMM_ERROR, internal code 17
    src = make_source()
    with pytest.raises(DeviceLost) as exc:
        src.start()
    msg = str(exc.value)
    assert "HD_COMM_ERROR" in msg and "0x0302" in msg and "internal error 17" in msg
    assert "\n" not in msg and msg.startswith("openhaptics:default")
    assert stub.log() == ["hdInitDevice"]  # nothing else was touched
    assert stub.pending_errors() == 0
    src.stop()
    src.stop()
    with pytest.raises(RuntimeError):
        src.read(0.0)


def test_device_already_in_use(stub, make_source):
    first = make_source()
    first.start()
    second = make_source()
    with pytest.raises(DeviceLost, match="HD_DEVICE_ALREADY_INITIATED"):
        second.start()
    assert first.read(0.0).seq > 0  # the first one is undisturbed


def test_scheduler_failure_releases_the_device(stub, make_source):
    stub.fail_scheduler(0x0304)  # HD_TIMER_ERROR
    src = make_source()
    with pytest.raises(DeviceLost, match=r"hdStartScheduler: HD_TIMER_ERROR \(0x0304"):
        src.start()
    assert stub.log()[-3:] == ["hdStopScheduler", "hdUnschedule", "hdDisableDevice"]
    assert stub.force_count() == 0
    stub.assert_clean()


def test_bad_continuous_force_is_refused(stub, make_source):
    stub.set_forces(3.3, 0.0)
    with pytest.raises(DeviceLost, match="continuous force"):
        make_source().start()
    assert stub.log()[-1] == "hdDisableDevice"


@pytest.mark.parametrize("where", ["end", "begin"])
@pytest.mark.parametrize("code", [0x0302, 0x0304, 0x0300])  # COMM, TIMER, DEVICE_FAULT
def test_fatal_error_mid_run_zeroes_force_and_loses_device(stub, make_source, where, code, backend):
    src = make_source(backend=backend, force_ramp_s=0.0)
    src.start()
    src.send_force(np.array([0.0, 0.5, 0.0]))
    assert wait_until(lambda: stub.force()[1] == 0.5)
    inject = stub.inject_error if where == "end" else stub.inject_error_at_begin
    inject(code, 9)
    assert wait_until(lambda: stub.callbacks_active() == 0)  # the callback ended itself
    np.testing.assert_array_equal(stub.force(), np.zeros(3))  # and left zero force
    with pytest.raises(DeviceLost) as exc:
        src.read(0.0)
    assert oh.error_name(code) in str(exc.value) and f"0x{code:04X}" in str(exc.value)
    n = stub.force_count()
    src.send_force(np.array([0.0, 0.5, 0.0]))  # ignored: nothing runs any more
    src.stop()
    src.stop()
    assert stub.force_count() == n
    np.testing.assert_array_equal(stub.force(), np.zeros(3))
    assert stub.log()[-3:] == ["hdStopScheduler", "hdUnschedule", "hdDisableDevice"]


def norms(stub, n=8192) -> np.ndarray:
    out = (ctypes.c_double * n)()
    k = stub.lib.stub_force_norms(out, n)
    return np.array(out[:k])


@pytest.mark.parametrize("where", ["end", "begin"])
@pytest.mark.parametrize("code", [0x0201, 0x0202, 0x0203, 0x0204])  # force errors
def test_force_error_pauses_and_ramps_back(stub, make_source, where, code, backend):
    """hduIsForceError codes: force off for that tick, back in over the ramp, recording on."""
    src = make_source(backend=backend, force_ramp_s=0.2, force_clear_s=0.05)
    src.start()
    f = np.array([0.0, 0.5, 0.0])
    src.send_force(f)
    assert wait_until(lambda: np.array_equal(stub.force(), f))
    before = stub.force_norm_count()
    inject = stub.inject_error if where == "end" else stub.inject_error_at_begin
    inject(code, 7)
    # back to the full force, through a ramp, the callback never ending
    assert wait_until(lambda: stub.force_norm_count() > before + 400)
    assert stub.callbacks_active() == 1
    after = norms(stub)[-(stub.force_norm_count() - before) :]
    zero = np.flatnonzero(after == 0.0)
    assert len(zero) >= 50  # off for at least the clear time (50 ticks)
    ramp = after[zero[-1] :]
    assert ramp[-1] == pytest.approx(0.5)
    steps = np.diff(ramp[: np.argmax(ramp >= 0.5) + 1])
    assert steps.max() <= 0.5 / (0.2 * 1000) * 1.0001  # never a step: 0.2 s at 1 kHz
    assert np.all(steps >= -1e-15)
    (warning,) = src.take_warnings()
    assert warning.code == code and warning.name == oh.error_name(code) and warning.count == 1
    assert src.read(0.0).seq > 0  # still a live device
    assert src.take_warnings() == []


def test_warm_motors_keep_the_force_off_until_they_clear(stub, make_source, backend):
    src = make_source(backend=backend, force_ramp_s=0.1, force_clear_s=0.02, warm_clear_s=0.2)
    src.start()
    f = np.array([0.4, 0.0, 0.0])
    src.send_force(f)
    assert wait_until(lambda: np.array_equal(stub.force(), f))
    before = stub.force_norm_count()
    stub.repeat_error(0x0200, 300)  # HD_WARM_MOTORS on 300 ticks in a row
    assert wait_until(lambda: stub.force_norm_count() > before + 700)
    after = norms(stub)[-(stub.force_norm_count() - before) :]
    first_zero = int(np.argmax(after == 0.0))
    back = first_zero + int(np.argmax(after[first_zero:] > 0.0))
    # off while the motors are warm (300 ticks) and for warm_clear_s after (200 ticks)
    assert back - first_zero >= 300 + 200 - 5
    assert after[-1] == pytest.approx(0.4)
    (spell,) = src.take_warnings()  # one spell of 300 ticks, more than the ring holds
    assert spell.name == "HD_WARM_MOTORS" and spell.count == 300
    assert stub.callbacks_active() == 1


def test_stalled_servo_times_out(stub, make_source):
    src = make_source(timeout_s=0.1)
    src.start()
    src.read(0.0)
    stub.pause_servo(1)
    with pytest.raises(DeviceLost, match="no servo reading"):
        read_until(src, lambda s: False, timeout_s=DEADLINE_S)
    stub.pause_servo(0)


# ---- stopping --------------------------------------------------------------------------


def test_stop_ramps_the_force_out_and_is_idempotent(stub, make_source, backend):
    interval = sys.getswitchinterval()
    src = make_source(backend=backend, force_ramp_s=0.1)
    src.start()
    # only the Python callback needs the GIL handed over sooner
    expected = 0.0005 if backend == "python" else interval
    assert sys.getswitchinterval() == pytest.approx(expected)
    assert src.servo_backend == backend
    src.send_force(np.array([0.3, 0.2, -0.1]))
    assert wait_until(lambda: stub.force()[0] == 0.3)
    full = float(np.linalg.norm([0.3, 0.2, -0.1]))
    before = stub.force_norm_count()
    src.stop()
    np.testing.assert_array_equal(stub.force(), np.zeros(3))
    assert stub.force_norm_at_unschedule() == 0.0  # zero was applied before unscheduling
    out = norms(stub)[-(stub.force_norm_count() - before) :]
    assert len(out) >= 100  # 0.1 s at 1 kHz: a ramp, not a step
    assert np.all(np.diff(out) <= 1e-15) and out[-1] == 0.0
    assert np.abs(np.diff(out)).max() <= full / 100 * 1.0001
    log = stub.log()
    # the SDK examples' order: stop the scheduler, unschedule, disable
    assert log[-3:] == ["hdStopScheduler", "hdUnschedule", "hdDisableDevice"]
    stub.assert_clean()
    src.stop()
    assert stub.log() == log  # the second stop touches nothing
    assert sys.getswitchinterval() == interval
    with pytest.raises(RuntimeError):
        src.read(0.0)
    assert src.stats.counts["servo_ticks"] > 0


def test_restart_after_stop(stub, make_source):
    src = make_source()
    with src:
        first = src.read(0.0).seq
    with src:
        assert src.read(0.0).seq >= 1
    assert first >= 1
    assert stub.log().count("hdInitDevice") == 2


def test_stop_before_start_loads_nothing(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("loaded")

    monkeypatch.setattr(oh, "load_library", boom)
    OpenHapticsSource().stop()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs a POSIX subprocess")
def test_exit_without_stop_releases_the_device(libhd):
    # A crashed recorder: the interpreter exits with the device started.
    code = textwrap.dedent(
        f"""
        import ctypes, numpy as np
        import wiggle.devices.openhaptics as oh
        stub = ctypes.CDLL({str(libhd)!r})
        def check():
            out = (ctypes.c_double * 3)()
            stub.stub_last_force(out)
            assert list(out) == [0.0, 0.0, 0.0], list(out)
            assert stub.stub_scheduler_running() == 0
            assert stub.stub_device_initialized() == 0
            print("released")
        import atexit; atexit.register(check)  # before start(): atexit runs it after ours
        src = oh.OpenHapticsSource(library={str(libhd)!r})
        src.start()
        src.send_force(np.array([0.4, 0.0, 0.0]))
        import time; time.sleep(0.05)
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "released"


@pytest.mark.parametrize("preset", [None, "study-icar2021"])
def test_wiggle_record_with_the_openhaptics_source(libhd, tmp_path, preset):
    """The whole recorder on the compiled stub: the CLI, the touch frame (also with the
    shipped study preset, whose "auto" frame is the Touch's own), the session."""
    import os
    import subprocess
    import sys

    from wiggle.files.session import read_session

    out = tmp_path / "touch.h5"
    env = {**os.environ, "WIGGLE_LIBHD": str(libhd)}
    res = subprocess.run(
        [
            str(Path(sys.executable).parent / "wiggle"),
            "record",
            "-o",
            str(out),
            "--source",
            "openhaptics",
            "--duration",
            "0.5",
            *(("--params", preset) if preset else ()),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert "touch" in res.stderr  # says which device frame it took
    s = read_session(out)
    assert s.info.complete and s.info.source.startswith("openhaptics")
    assert len(s) == 51
    assert s.info.device_info["max_continuous_force"] == pytest.approx(0.88)
    assert s.info.params["device"]["frame"] == "touch"
    np.testing.assert_allclose(s.samples.device, 0.0, atol=1e-12)  # the stub holds still


def test_recorder_keeps_going_through_force_errors_and_stops_on_comm_loss(
    stub, make_source, tmp_path, backend
):
    """Force errors become device_warning events while the recording goes on; a
    communication error ends it with zero force and the session kept."""
    import threading

    from wiggle.files.session import read_session
    from wiggle.params import Params
    from wiggle.recorder import Recorder, RecordOptions

    stub.set_sine(5.0, 1.0)  # 5 mm at 1 Hz: the loop sends a restoring force
    src = make_source(backend=backend, force_ramp_s=0.05, force_clear_s=0.02)
    out = tmp_path / "s.h5"
    rec = Recorder(src, Params(), out, options=RecordOptions(duration_s=3.0))

    def faults():
        time.sleep(0.5)
        stub.inject_error(0x0203, 1)  # HD_EXCEEDED_MAX_VELOCITY: recoverable
        time.sleep(0.4)
        stub.repeat_error(0x0200, 150)  # warm motors for 150 ticks
        time.sleep(0.6)
        stub.inject_error(0x0302, 2)  # HD_COMM_ERROR: the end

    threading.Thread(target=faults, daemon=True).start()
    summary = rec.run()
    assert summary.device_lost and "HD_COMM_ERROR" in summary.stop_reason
    assert summary.device_warnings == 2
    s = read_session(out)
    assert s.info.complete and 1.2 < s.samples.t[-1] < 2.5  # went on past both force errors
    kinds = list(s.events.kind)
    warnings = [r for k, r in zip(kinds, s.events.reference, strict=True) if k == "device_warning"]
    assert warnings[0] == "HD_EXCEEDED_MAX_VELOCITY (0x0203) x1"
    assert warnings[1].startswith("HD_WARM_MOTORS (0x0200) x")
    assert 100 <= int(warnings[1].rsplit("x", 1)[1]) <= 150  # one spell, every tick counted
    np.testing.assert_array_equal(stub.force(), np.zeros(3))


def test_ramps_are_in_ticks_of_the_reported_update_rate(stub, make_source, backend):
    """HD_UPDATE_RATE is queried, not assumed: a device reporting 500 Hz ramps over half as
    many ticks for the same ramp time."""
    stub.set_update_rate(500)
    src = make_source(backend=backend, force_ramp_s=0.2)
    src.start()
    assert src.update_rate_hz == 500.0 and src.device_info()["update_rate_hz"] == 500.0
    f = np.array([0.0, 0.0, 0.6])
    src.send_force(f)
    assert wait_until(lambda: np.array_equal(stub.force(), f))
    before = stub.force_norm_count()
    src.stop()  # the ramp out: the gain falls 1 / (0.2 s * 500 Hz) per tick
    ramp = norms(stub)[-(stub.force_norm_count() - before) :]
    falling = -np.diff(ramp)
    np.testing.assert_allclose(falling.max(), 0.6 / (0.2 * 500), rtol=1e-9)  # 100 ticks
    assert abs(np.count_nonzero(falling > 1e-12) - 100) <= 1  # rounding of the last step


def test_force_gain_is_the_share_the_device_applies(stub, make_source, backend):
    """``force_gain()`` reads the servo's ramp gain: below 1 while the force ramps in at the
    start, and the force the stub was set to is that share of the command, to within the
    ramp's steps between the two reads (the servo keeps ticking)."""
    src = make_source(backend=backend, force_ramp_s=0.5)
    assert src.force_gain() == 0.0  # not started: nothing applied
    src.start()
    f = np.array([0.0, 0.4, 0.0])
    src.send_force(f)
    seen = []
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        g = src.force_gain()
        applied = float(np.linalg.norm(stub.force()))
        seen.append((g, applied))
        if g >= 1.0:
            break
        time.sleep(0.01)
    gains = np.array([g for g, _ in seen])
    assert gains[-1] == 1.0 and (gains[:-1] < 1.0).all() and len(gains) > 10  # a ramp
    assert np.all(np.diff(gains) >= 0)
    step = 0.4 / (0.5 * 1000)  # one servo tick's ramp at 1 kHz
    for g, applied in seen[1:-1]:
        assert abs(applied - g * 0.4) <= 20 * step  # the reads are a few ticks apart
