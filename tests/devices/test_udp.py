"""The UDP device source and the example bridge, over real sockets on 127.0.0.1 only.

Packets are built and parsed here with their own ``struct`` formats and byte offsets written
from the protocol description, not with the module's constants, so a layout mistake in
``wiggle.devices.udp`` fails. Every wait polls against a generous deadline; nothing asserts
on how long something took.
"""

from __future__ import annotations

import importlib.util
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from conftest import REPO

from wiggle.devices.base import DeviceLost, DeviceSample
from wiggle.devices.udp import (
    FORCE_SIZE,
    PACKET_SIZE,
    UdpSource,
    parse_udp_spec,
    serial_delta,
)

LOOPBACK = "127.0.0.1"
DEADLINE_S = 10.0  # generous: a loaded 2-core machine
EXAMPLE = REPO / "examples" / "udp_device.py"

# Written from the protocol text, independently of the module.
DEVICE_FMT = "<4sIddddI"
FORCE_FMT = "<4sIddd"


class Bridge:
    """The device side of the link: a loopback socket that sends device packets."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.settimeout(DEADLINE_S)
        self.dest = (LOOPBACK, port)

    def send(self, seq: int, t: float = 0.0, pos=(0.0, 0.0, 0.0), buttons: int = 0) -> None:
        self.raw(struct.pack(DEVICE_FMT, b"WGL1", seq, t, *pos, buttons))

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def recv_force(self) -> tuple[int, np.ndarray]:
        data, _ = self.sock.recvfrom(2048)
        assert len(data) == 32, len(data)
        assert data[:4] == b"WGF1"
        seq = int.from_bytes(data[4:8], "little")
        force = np.array([struct.unpack_from("<d", data, 8 + 8 * i)[0] for i in range(3)])
        # The same bytes through the whole-packet format agree with the offsets.
        magic, seq2, *f2 = struct.unpack(FORCE_FMT, data)
        assert (magic, seq2) == (b"WGF1", seq) and np.array_equal(f2, force)
        return seq, force

    def no_packet(self, wait_s: float = 0.05) -> bool:
        """True if nothing is waiting (after a short wait; only used where nothing is expected)."""
        self.sock.settimeout(wait_s)
        try:
            self.sock.recvfrom(2048)
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(DEADLINE_S)
        return False

    def close(self) -> None:
        self.sock.close()


def make_source(**kw) -> UdpSource:
    # Long timeouts unless a test is about them, so a slow machine never trips one.
    kw = {"timeout_s": 60.0, "first_timeout_s": 60.0, "resync_s": None, **kw}
    return UdpSource(LOOPBACK, 0, **kw)


@pytest.fixture
def link() -> Iterator[tuple[UdpSource, Bridge]]:
    src = make_source()
    src.start()
    bridge = Bridge(src.port)
    try:
        yield src, bridge
    finally:
        src.stop()
        bridge.close()


def read_until(src: UdpSource, pred: Callable[[DeviceSample], bool]) -> DeviceSample:
    """Poll read() until ``pred(sample)``; fails after DEADLINE_S."""
    deadline = time.monotonic() + DEADLINE_S
    while True:
        sample = src.read(0.0)
        if pred(sample):
            return sample
        if time.monotonic() > deadline:
            raise AssertionError(f"no sample matching the condition; last {sample}")
        time.sleep(0.001)


def read_seq(src: UdpSource, seq: int) -> DeviceSample:
    return read_until(src, lambda s: s.seq == seq)


# --------------------------------------------------------------------------------------
# Protocol constants, specs, serial numbers
# --------------------------------------------------------------------------------------


def test_packet_sizes():
    assert struct.calcsize(DEVICE_FMT) == PACKET_SIZE == 44
    assert struct.calcsize(FORCE_FMT) == FORCE_SIZE == 32


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("udp", ("127.0.0.1", 5005)),
        ("udp:6000", ("127.0.0.1", 6000)),
        ("udp:0", ("127.0.0.1", 0)),
        ("udp:192.168.1.20:6000", ("192.168.1.20", 6000)),
        ("udp:localhost:5005", ("localhost", 5005)),
        ("udp://127.0.0.1:5006", ("127.0.0.1", 5006)),
        ("udp:[::1]:5005", ("::1", 5005)),
    ],
)
def test_parse_udp_spec(spec, expected):
    assert parse_udp_spec(spec) == expected


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("", "expected udp"),
        ("tcp:5005", "expected udp"),
        ("udpx", "expected udp"),
        ("udp:", "port must be an integer"),
        ("udp:70000", "port must be an integer 0-65535, got '70000'"),
        ("udp:-1", "port must be an integer"),
        ("udp:abc", "port must be an integer"),
        ("udp:host:", "port must be an integer"),
        ("udp::5005", "empty host"),
        ("udp:a:b:5005", "too many ':'"),
        ("udp:[::1", "missing ']'"),
        ("udp:[::1]", "missing ':PORT'"),
        ("udp://127.0.0.1", "missing ':PORT'"),
        ("udp:my host:5005", "whitespace"),
    ],
)
def test_parse_udp_spec_errors(spec, needle):
    with pytest.raises(ValueError) as e:
        parse_udp_spec(spec)
    msg = str(e.value)
    assert needle in msg and repr(spec) in msg and "\n" not in msg


def test_serial_delta():
    assert serial_delta(5, 4) == 1
    assert serial_delta(4, 5) == -1
    assert serial_delta(7, 7) == 0
    assert serial_delta(0, 2**32 - 1) == 1  # the wrap is one step forward
    assert serial_delta(2**32 - 1, 0) == -1
    assert serial_delta(2**31 - 1, 0) == 2**31 - 1
    assert serial_delta(2**31, 0) < 0  # undefined in RFC 1982: counts as older


def test_name_port_and_device_info():
    src = make_source()
    with src:
        assert src.port != 0
        assert src.name == f"udp://127.0.0.1:{src.port}"
        assert src.clocked is False
        assert src.device_info() == {"model": "udp bridge", "address": src.name, "bridge": None}


def test_bind_conflict_is_device_lost():
    with make_source() as first:
        second = UdpSource(LOOPBACK, first.port)
        with pytest.raises(DeviceLost, match=rf"cannot bind udp://127\.0\.0\.1:{first.port}"):
            second.start()
        second.stop()  # after a failed start: harmless


def test_read_before_start_is_an_error():
    with pytest.raises(RuntimeError, match="not started"):
        make_source().read(0.0)


# --------------------------------------------------------------------------------------
# The link
# --------------------------------------------------------------------------------------


def test_round_trip(link):
    src, bridge = link
    bridge.send(7, t=1.25, pos=(0.01, -0.02, 0.03), buttons=5)
    sample = src.read(3.0)  # the first read waits for the packet
    assert sample.seq == 7 and sample.buttons == 5 and sample.t_device == 1.25
    assert sample.position.dtype == np.float64
    np.testing.assert_array_equal(sample.position, [0.01, -0.02, 0.03])

    src.send_force(np.array([0.1, -0.2, 0.3]))
    seq, force = bridge.recv_force()
    assert seq == 7
    np.testing.assert_array_equal(force, [0.1, -0.2, 0.3])
    assert src.stats.counts["answered"] == 1 and src.stats.counts["accepted"] == 1
    assert src.device_info()["bridge"] == f"127.0.0.1:{bridge.sock.getsockname()[1]}"

    # No new packet: read returns the same sample, and it is not answered twice.
    assert src.read(4.0).seq == 7
    src.send_force(np.array([0.5, 0.5, 0.5]))
    assert src.stats.counts["answered"] == 1

    bridge.send(8, t=1.26, pos=(0.0, 0.0, 0.0))
    read_seq(src, 8)
    src.send_force(np.zeros(3))
    assert bridge.recv_force()[0] == 8
    assert src.stats.counts["answered"] == 2


def test_force_before_any_packet_is_not_sent_and_bad_force_refused(link):
    src, _ = link
    src.send_force(np.array([1.0, 0.0, 0.0]))
    assert src.stats.counts["answered"] == 0
    with pytest.raises(ValueError, match="finite"):
        src.send_force(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="3 finite"):
        src.send_force(np.zeros(2))


def test_bridge_starting_after_the_recorder(link):
    src, bridge = link
    timer = threading.Timer(0.2, bridge.send, args=(3,), kwargs={"pos": (0.0, 0.0, 0.01)})
    timer.start()
    try:
        sample = src.read(0.0)  # blocks until the packet comes (first_timeout_s is 60 s)
    finally:
        timer.join()
    assert sample.seq == 3 and sample.position[2] == 0.01


def test_newest_packet_wins_and_older_ones_are_superseded(link):
    src, bridge = link
    for seq in range(1, 6):
        bridge.send(seq, pos=(seq * 0.001, 0.0, 0.0))
    sample = read_seq(src, 5)
    assert sample.position[0] == 0.005
    src.send_force(np.zeros(3))
    assert bridge.recv_force()[0] == 5
    counts = src.stats.counts
    assert counts["accepted"] == 5 and counts["answered"] == 1
    # Packets 1-4 were overtaken before they were answered (how many read() saw depends on timing).
    assert counts["superseded"] == 4


def test_short_button_press_between_reads_is_kept(link):
    src, bridge = link
    bridge.send(1, buttons=0)
    read_seq(src, 1)
    bridge.send(2, buttons=1)  # a one-packet "done" click ...
    bridge.send(3, buttons=0)  # ... overtaken before the loop read it
    bridge.send(4, buttons=2)
    seen = [read_until(src, lambda s: s.seq >= 2)]
    while seen[-1].seq != 4:  # however many of them one read() happens to take
        seen.append(read_until(src, lambda s, last=seen[-1].seq: s.seq > last))
    assert any(s.buttons & 1 for s in seen)  # the click got through
    assert seen[-1].buttons & 2
    assert src.read(0.0) is seen[-1]  # the same sample again
    bridge.send(5, buttons=0)
    assert read_seq(src, 5).buttons == 0


def test_old_and_duplicate_packets_dropped(link):
    src, bridge = link
    bridge.send(10, pos=(0.01, 0.0, 0.0))
    read_seq(src, 10)
    bridge.send(5, pos=(0.05, 0.0, 0.0))  # older
    bridge.send(10, pos=(0.07, 0.0, 0.0))  # duplicate
    bridge.send(11, pos=(0.02, 0.0, 0.0))  # a sentinel: loopback keeps the order
    sample = read_seq(src, 11)
    assert sample.position[0] == 0.02
    assert src.stats.counts["dropped_old"] == 2
    assert src.stats.counts["accepted"] == 2


def test_wrong_size_and_magic_counted_and_ignored(link):
    src, bridge = link
    good = struct.pack(DEVICE_FMT, b"WGL1", 1, 0.0, 0.1, 0.2, 0.3, 0)
    bridge.raw(good[:-1])  # 43 bytes
    bridge.raw(good + b"\0")  # 45 bytes
    bridge.raw(good + b"\0" * 4)  # 48 bytes (a padded layout)
    bridge.raw(b"")  # empty datagram
    bridge.raw(b"XGL1" + good[4:])  # wrong magic
    bridge.raw(struct.pack(FORCE_FMT, b"WGF1", 1, 0.0, 0.0, 0.0))  # a force packet sent back
    bridge.send(2, pos=(0.0, 0.0, 0.04))
    sample = read_seq(src, 2)
    assert sample.position[2] == 0.04
    assert src.stats.counts["malformed"] == 6
    assert src.stats.counts["accepted"] == 1


def test_non_finite_counted_and_ignored(link):
    src, bridge = link
    bridge.send(1, pos=(np.nan, 0.0, 0.0))
    bridge.send(2, pos=(0.0, np.inf, 0.0))
    bridge.send(3, t=np.nan)
    bridge.send(4, pos=(0.0, 0.0, 0.0), buttons=1)
    sample = read_seq(src, 4)
    assert sample.buttons == 1
    assert src.stats.counts["non_finite"] == 3
    assert src.stats.counts["accepted"] == 1


def test_seq_wrap_around(link):
    src, bridge = link
    top = 2**32 - 1
    for seq in (top - 1, top, 0, 1):
        bridge.send(seq)
    last = read_seq(src, 2**32 + 1)  # unwrapped: keeps increasing across the wrap
    assert last.seq % 2**32 == 1
    src.send_force(np.array([0.0, 1.0, 0.0]))
    assert bridge.recv_force()[0] == 1  # the wire seq
    bridge.send(top)  # from before the wrap: old
    bridge.send(2)
    read_seq(src, 2**32 + 2)
    counts = src.stats.counts
    assert counts["dropped_old"] == 1 and counts["accepted"] == 5


def test_restarted_bridge_is_resynced():
    src = make_source(resync_s=0.05)
    bridge = Bridge(0)
    with src:
        bridge.dest = (LOOPBACK, src.port)
        bridge.send(1000)
        read_seq(src, 1000)
        time.sleep(0.1)  # longer than resync_s without an accepted packet
        bridge.send(0)  # the bridge restarted from 0
        sample = read_until(src, lambda s: s.seq != 1000)
        assert sample.seq > 1000 and sample.seq % 2**32 == 0
        assert src.stats.counts["resync"] == 1
        src.send_force(np.zeros(3))
        assert bridge.recv_force()[0] == 0
    bridge.close()


def test_first_packet_timeout_message():
    with make_source(first_timeout_s=0.3) as src:
        with pytest.raises(DeviceLost) as e:
            src.read(0.0)
    assert str(e.value) == (
        f"no packet from udp://127.0.0.1:{src.port} for 0.3 s: device bridge not started?"
    )


def test_timeout_after_packets_message_names_what_was_ignored():
    src = make_source(timeout_s=0.2)
    with src:
        bridge = Bridge(src.port)
        bridge.send(1)
        read_seq(src, 1)
        bridge.raw(b"WGL1" + bytes(44))  # 48 bytes: counted, does not keep the link alive
        deadline = time.monotonic() + DEADLINE_S
        with pytest.raises(DeviceLost) as e:
            while time.monotonic() < deadline:
                src.read(0.0)
                time.sleep(0.01)
        bridge.close()
    msg = str(e.value)
    assert msg.startswith(
        f"no packet from udp://127.0.0.1:{src.port} for 0.2 s: device bridge gone?"
    )
    assert "1 malformed (last: 48 bytes; the protocol needs 44 bytes" in msg
    assert "\n" not in msg


def test_stop_sends_zero_force_and_is_idempotent(link):
    src, bridge = link
    bridge.send(41, pos=(0.02, 0.0, 0.0))
    read_seq(src, 41)
    src.send_force(np.array([-0.4, 0.0, 0.0]))
    assert bridge.recv_force() == (41, pytest.approx([-0.4, 0.0, 0.0]))
    src.stop()
    seq, force = bridge.recv_force()
    assert seq == 41 and np.array_equal(force, np.zeros(3))
    src.stop()  # again: nothing sent, no error
    assert bridge.no_packet()
    with pytest.raises(RuntimeError):
        src.read(0.0)


def test_stop_before_start_and_without_packets():
    src = make_source()
    src.stop()
    src.start()
    src.stop()
    src.stop()


# --------------------------------------------------------------------------------------
# The example bridge
# --------------------------------------------------------------------------------------


def load_example():
    spec = importlib.util.spec_from_file_location("udp_device_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


def play_example(args: list[str], stiffness: float) -> tuple[subprocess.CompletedProcess, list]:
    """Run the example against a UdpSource that answers f = -stiffness * position."""
    samples = []
    with make_source(first_timeout_s=30.0) as src:
        proc = subprocess.Popen(
            [sys.executable, str(EXAMPLE), "--port", str(src.port), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 60.0
            while proc.poll() is None and time.monotonic() < deadline:
                try:
                    sample = src.read(0.0)  # the first read waits for the sender to start
                except DeviceLost:
                    proc.kill()
                    raise AssertionError(
                        f"the example sent nothing: {proc.communicate()}"
                    ) from None
                if not samples or sample.seq != samples[-1].seq:
                    samples.append(sample)
                src.send_force(-stiffness * sample.position)
                time.sleep(0.002)
            out, err = proc.communicate(timeout=DEADLINE_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), samples


LINE = re.compile(
    r"t +(?P<t>[\d.]+) s  sent seq (?P<seq>\d+)  answer seq (?P<aseq>\d+)  "
    r"pos (?P<pos>\S+ \S+ \S+) m  force (?P<force>\S+ \S+ \S+) N  rtt (?P<rtt>[\d.]+) ms"
)
SUMMARY = re.compile(
    r"sent (\d+), answered (\d+), mean round-trip ([\d.]+) ms .*late skipped (\d+)\)"
)


def test_example_sine_against_source():
    res, samples = play_example(
        ["--sine", "0.02:2:y", "--rate", "200", "--duration", "0.5", "--print-every", "20"],
        stiffness=100.0,
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    summary = SUMMARY.search(lines[-1])
    assert summary, lines[-1]
    sent, answered = int(summary[1]), int(summary[2])
    # 0 .. 0.5 s at 200 Hz in real time; a stalled machine makes the sender skip, not burst.
    assert sent + int(summary[4]) == 101
    assert 1 <= answered <= sent
    status = [m for m in map(LINE.match, lines[:-1]) if m]
    assert status, res.stdout  # at least one line with an answer
    for m in status:
        pos = np.array(m["pos"].split(), dtype=float)
        force = np.array(m["force"].split(), dtype=float)
        # Both printed to 5 decimals: the position's rounding is multiplied by the stiffness.
        np.testing.assert_allclose(force, -100.0 * pos, atol=100.0 * 0.5e-5 + 0.5e-5 + 1e-9)
        assert int(m["aseq"]) <= int(m["seq"])
    # What the source saw: a sine along y of 2 cm, seqs increasing, t from the sender.
    pos = np.array([s.position for s in samples])
    assert np.all(pos[:, [0, 2]] == 0.0) and np.abs(pos[:, 1]).max() <= 0.02 + 1e-12
    assert np.all(np.diff([s.seq for s in samples]) > 0)


def test_example_csv_mm_and_presses_against_source(tmp_path):
    csv = tmp_path / "demo.csv"
    rows = [f"{0.01 * i:.2f},{10.0 + i:.1f},0,-5,{1 if i == 20 else 0}" for i in range(41)]
    csv.write_text("# a demo recording, mm\nt,dev_x,dev_y,dev_z,buttons\n" + "\n".join(rows) + "\n")
    res, samples = play_example([str(csv), "--units", "mm", "--rate", "100"], stiffness=10.0)
    assert res.returncode == 0, res.stderr
    summary = SUMMARY.search(res.stdout.splitlines()[-1])
    assert summary and int(summary[1]) + int(summary[4]) == 41  # 0 .. 0.4 s, the CSV's span
    pos = np.array([s.position for s in samples])
    assert np.all((pos[:, 0] >= 0.010 - 1e-12) & (pos[:, 0] <= 0.050 + 1e-12))  # mm -> m
    np.testing.assert_allclose(pos[:, 2], -0.005)
    assert any(s.buttons & 1 for s in samples)  # the press row came through


def test_example_reports_when_nothing_answers():
    # A bound but silent socket plays the absent recorder.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind((LOOPBACK, 0))
        res = subprocess.run(
            [
                *(sys.executable, str(EXAMPLE), "--port", str(silent.getsockname()[1])),
                *("--sine", "0.01:1", "--rate", "100", "--duration", "0.05", "--linger", "0"),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert res.returncode == 1
    assert "answered 0, mean round-trip n/a" in res.stdout
    assert "no force packet came back" in res.stderr


def test_example_csv_loader_and_signal(tmp_path):
    ex = load_example()
    csv = tmp_path / "a.csv"
    csv.write_text(
        "# c\n\nbuttons, t, dev_x, dev_y, dev_z\n0,0.0,0,0,0\n1,0.1,10,0,0\n0,0.2,20,0,0\n"
    )
    track = ex.load_csv(csv, "mm")
    np.testing.assert_allclose(track.position[:, 0], [0.0, 0.01, 0.02])
    assert track.duration == pytest.approx(0.2)
    signal = ex.track_signal(track)
    assert signal(0.0)[2] == 0
    t_dev, p, buttons = signal(0.15)  # the press row at 0.1 s lies in (0, 0.15]
    assert t_dev == pytest.approx(0.15) and p[0] == pytest.approx(0.015) and buttons == 1
    assert signal(0.18)[2] == 1  # no new row: the latest row's buttons (held)
    assert signal(0.25)[2] == 0  # the row at 0.2 s released it

    bad = tmp_path / "bad.csv"
    bad.write_text("t,dev_x,dev_y,dev_z\n0,0,0,0\n0,1,1,1\n")
    with pytest.raises(ValueError, match=r"line 3: t must strictly increase"):
        ex.load_csv(bad)
    assert ex.parse_sine("0.02:1.5:z") == (0.02, 1.5, 2)
