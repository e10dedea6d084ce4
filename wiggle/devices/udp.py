"""UDP device source (``--source udp[:HOST:PORT]``): any haptic device behind a small bridge.

A *device bridge* is a program next to the device (any language) that reads the device and
talks to the recorder over UDP. The recorder binds ``HOST:PORT`` (default
``127.0.0.1:5005``); the bridge sends it device packets and applies the force packets it
gets back. ``examples/udp_device.py`` is a runnable bridge that plays a CSV or a sine.

Protocol
--------
All fields little-endian, no padding (Python ``struct`` formats given; sizes checked with
``struct.calcsize``).

Device packet, bridge -> recorder, ``"<4sIddddI"``, **44 bytes**::

    offset size  field
         0    4  magic    b"WGL1"
         4    4  seq      u32, +1 per packet, wraps from 2**32 - 1 to 0
         8    8  t        f64, the bridge's time stamp, s
        16   24  x, y, z  3 x f64, endpoint deviation from the zero position, m, device frame
        40    4  buttons  u32 bitmask, bit 0 = button 1 ("done")

Force packet, recorder -> bridge, ``"<4sIddd"``, **32 bytes**, sent to the source address of
the device packet it answers::

    offset size  field
         0    4  magic    b"WGF1"
         4    4  seq      u32, the seq of the device packet answered
         8   24  fx, fy, fz  3 x f64, force, N, device frame (already clamped to the limit)

Rules on the recorder side (this module):

- A device packet is *accepted* if it has exactly 44 bytes, the magic ``b"WGL1"``, finite
  ``t``/``x``/``y``/``z``, and a seq newer than the newest accepted one in serial-number
  arithmetic (RFC 1982, 32 bits: ``s`` is newer than ``n`` when
  ``0 < (s - n) mod 2**32 < 2**31``), so the wrap from ``2**32 - 1`` to ``0`` is seamless.
  Older and duplicate seqs are dropped (``dropped_old``); wrong size or magic are ignored
  (``malformed``); non-finite values are ignored (``non_finite``).
- Bridge restart: a bridge that restarts from seq 0 would look "old" forever. If older
  packets keep coming while nothing was accepted for ``resync_s`` (default 0.25 s, far
  longer than any reordering delay), the next one is accepted as a new stream (``resync``).
- Each accepted packet is answered at most once, by the first ``send_force`` after it was
  read; packets that were overtaken by a newer one before the recorder used them are
  never answered (``superseded``): a bridge sending faster than the recorder's loop gets
  fewer answers than it sends.
- ``read()`` returns the newest packet's position; its buttons are the OR of every packet
  accepted since the previous ``read()``, so a one-packet button press is not lost between reads.
- ``stop()`` sends one more force packet, zero force, with the newest seq (already answered).

So a bridge should apply every force packet whose seq is not older (RFC 1982) than the last
one it applied -- *equal* seqs included, or it misses the final zero force -- and should
zero the force itself if no force packet came for a while (its own watchdog: UDP gives no
delivery guarantee, and a recorder that is killed cannot send anything).

Timeouts: the first ``read()`` waits up to ``first_timeout_s`` (default 10 s) after
``start()`` for the first packet, so the bridge may start after the recorder; afterwards,
``read()`` raises :class:`~wiggle.devices.base.DeviceLost` when nothing was accepted for
``timeout_s`` (default 1 s): ``no packet from udp://127.0.0.1:5005 for 1.0 s: device bridge
gone?`` (plus what was ignored meanwhile, when something was).

Design: no receiver thread. ``read()`` drains the non-blocking socket (every queued
datagram, oldest first) and keeps the newest accepted packet. The freshest sample the loop
can use is the newest one in the kernel's queue at the moment it reads, which is exactly
what the drain returns; a thread could not deliver anything newer, but would have to win
the GIL from the loop (up to ``sys.getswitchinterval()``, 5 ms, per packet when the loop is
busy in Python) and would need locks. The drain also times packets by when the *recorder*
got to them, so a stall of the recorder itself never reads as a lost device. The receive
buffer is enlarged (best effort) so a long stall does not overflow it.
The source is used from one thread (the recorder's loop); it is not thread-safe.
"""

from __future__ import annotations

import errno
import math
import select
import socket
import struct
import time
from types import TracebackType
from typing import Any

import numpy as np

from wiggle.devices.base import DeviceLost, DeviceSample, OperatorView, SourceStats
from wiggle.limits import MAX_POSITION_M

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 5005
DEFAULT_TIMEOUT_S = 1.0
DEFAULT_FIRST_TIMEOUT_S = 10.0
DEFAULT_RESYNC_S = 0.25

PACKET_MAGIC = b"WGL1"
PACKET_FORMAT = "<4sIddddI"
PACKET = struct.Struct(PACKET_FORMAT)
PACKET_SIZE = PACKET.size  # 44 bytes

FORCE_MAGIC = b"WGF1"
FORCE_FORMAT = "<4sIddd"
FORCE = struct.Struct(FORCE_FORMAT)
FORCE_SIZE = FORCE.size  # 32 bytes

SEQ_MODULUS = 2**32
_SEQ_HALF = 2**31

#: The counters in :attr:`UdpSource.stats`, all present from the start.
STAT_KEYS = (
    "accepted",  # valid device packets taken as the newest sample
    "answered",  # force packets sent by send_force (one per accepted packet at most)
    "superseded",  # accepted packets overtaken by a newer one before they were answered
    "dropped_old",  # older or duplicate seq
    "malformed",  # wrong size or wrong magic
    "non_finite",  # NaN or Inf in t or the position, or a position beyond MAX_POSITION_M
    "resync",  # older seqs taken as a restarted bridge
    "send_failed",  # answers the kernel refused (send buffer full)
)

# Receive buffer larger than a packet, so an oversized datagram shows its real (or at least a
# larger) size instead of being truncated to a valid-looking 44 bytes.
_RECV_BUFFER_BYTES = 2048
# Bounds one drain, so a flood cannot keep read() from returning; the rest waits for the next read.
_MAX_DRAIN = 4096
# Asked for (the kernel may cap it): ~1 s of a 1 kHz bridge, allowing for per-datagram overhead.
_SO_RCVBUF_BYTES = 1 << 20

_SPEC_FORMS = "expected udp, udp:PORT or udp:HOST:PORT (IPv6 as udp:[ADDR]:PORT)"


def parse_udp_spec(spec: str) -> tuple[str, int]:
    """Host and port of a ``--source`` spec ``udp``, ``udp:PORT`` or ``udp:HOST:PORT``.

    ``udp://HOST:PORT`` (the form recorded in a session's ``source``) and bracketed IPv6
    hosts (``udp:[::1]:5005``) are accepted too. Port 0 means "any free port".

    Parameters
    ----------
    spec : the source spec.

    Returns
    -------
    (host, port) : the host as given (default ``127.0.0.1``) and the port (default 5005).

    Raises
    ------
    ValueError
        with a one-line message naming the spec and what is wrong with it.
    """
    if spec == "udp":
        return DEFAULT_HOST, DEFAULT_PORT
    if spec.startswith("udp://"):
        rest, host_required = spec[len("udp://") :], True
    elif spec.startswith("udp:"):
        rest, host_required = spec[len("udp:") :], False
    else:
        raise ValueError(f"bad udp source {spec!r}: {_SPEC_FORMS}")

    def bad(why: str) -> ValueError:
        return ValueError(f"bad udp source {spec!r}: {why} ({_SPEC_FORMS})")

    if rest.startswith("["):
        end = rest.find("]")
        if end < 0:
            raise bad("missing ']' after the IPv6 address")
        host, after = rest[1:end], rest[end + 1 :]
        if not after.startswith(":"):
            raise bad("missing ':PORT' after the IPv6 address")
        port_text = after[1:]
    elif ":" in rest:
        host, _, port_text = rest.rpartition(":")
        if ":" in host:
            raise bad("too many ':' (write an IPv6 address in brackets)")
    elif host_required:
        raise bad("missing ':PORT'")
    else:
        host, port_text = DEFAULT_HOST, rest
    if not host:
        raise bad("empty host")
    if any(c.isspace() for c in host):
        raise bad(f"host {host!r} contains whitespace")
    if not (port_text.isascii() and port_text.isdigit()) or int(port_text) > 65535:
        raise bad(f"port must be an integer 0-65535, got {port_text!r}")
    return host, int(port_text)


def serial_delta(seq: int, ref: int) -> int:
    """How far u32 ``seq`` is ahead of ``ref`` in serial-number arithmetic (RFC 1982).

    Parameters
    ----------
    seq, ref : sequence numbers in ``[0, 2**32)``.

    Returns
    -------
    int in ``[-2**31, 2**31)``: positive when ``seq`` is newer, 0 for the same, negative when
    older. The distance of exactly ``2**31``, undefined in RFC 1982, counts as older.
    """
    d = (seq - ref) % SEQ_MODULUS
    return d - SEQ_MODULUS if d >= _SEQ_HALF else d


def format_address(host: str, port: int) -> str:
    """``HOST:PORT``, with an IPv6 host in brackets."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _fmt_s(seconds: float) -> str:
    # "1.0", "10.0", "0.25": one decimal unless the value needs more.
    return f"{seconds:.1f}" if round(seconds, 1) == seconds else f"{seconds:g}"


class UdpSource:
    """A live device reached through a UDP device bridge (protocol in the module docstring).

    Parameters
    ----------
    host : local address to bind (default ``127.0.0.1``, loopback only; a LAN interface's
        address or ``0.0.0.0`` to accept a bridge on another machine).
    port : UDP port to bind; 0 picks a free one (see :attr:`port` after :meth:`start`).
    timeout_s : ``read()`` raises DeviceLost when no packet was accepted for this long, s.
    first_timeout_s : how long the first ``read()`` waits after ``start()`` for the first
        packet, s (the bridge may start after the recorder).
    resync_s : older seqs arriving while nothing was accepted for this long, s, are taken as a
        restarted bridge and accepted; None never does.

    Attributes
    ----------
    stats : counters (:data:`STAT_KEYS`) for the recording's report.
    clocked : False: a live source, ``read(t)`` ignores ``t`` and returns the newest sample.
    """

    clocked: bool = False

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        first_timeout_s: float = DEFAULT_FIRST_TIMEOUT_S,
        resync_s: float | None = DEFAULT_RESYNC_S,
    ) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"udp port must be 0-65535, got {port}")
        for key, value in (("timeout_s", timeout_s), ("first_timeout_s", first_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"udp {key} must be a positive number of seconds, got {value}")
        if resync_s is not None and not (math.isfinite(resync_s) and resync_s > 0):
            raise ValueError(f"udp resync_s must be positive seconds or None, got {resync_s}")
        self.host = host
        self._port = port
        self.timeout_s = float(timeout_s)
        self.first_timeout_s = float(first_timeout_s)
        self.resync_s = None if resync_s is None else float(resync_s)
        self.stats = SourceStats({k: 0 for k in STAT_KEYS})
        self._sock: socket.socket | None = None
        self._buf = bytearray(_RECV_BUFFER_BYTES)
        self._reset()

    @classmethod
    def from_spec(cls, spec: str, **kwargs: Any) -> UdpSource:
        """A source for ``udp[:HOST:PORT]`` (see :func:`parse_udp_spec`); kwargs as the constructor."""
        host, port = parse_udp_spec(spec)
        return cls(host, port, **kwargs)

    def _reset(self) -> None:
        self._t_start = time.monotonic()  # s, monotonic clock, when start() bound the socket
        self._t_accept = math.nan  # s, monotonic, when the newest packet was accepted
        self._newest: DeviceSample | None = None
        self._newest_wire_seq = 0  # the newest packet's seq as sent (u32)
        self._peer: Any = None  # the newest packet's source address
        self._answered_seq: int | None = None  # unwrapped seq last answered by send_force
        self._returned_seq: int | None = None  # unwrapped seq last returned by read
        self._ignored: dict[str, int] = {}  # what was ignored since the last accepted packet
        self._last_malformed = ""

    # -- identity -----------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The UDP port: the bound one after :meth:`start` (useful with port 0), else the configured one."""
        return self._port

    @property
    def name(self) -> str:
        """``udp://HOST:PORT``, as recorded in the session's ``source`` attribute."""
        return f"udp://{format_address(self.host, self._port)}"

    def device_info(self) -> dict[str, Any]:
        """Model, the bound address and the bridge's address (None before its first packet)."""
        peer = None if self._peer is None else format_address(str(self._peer[0]), self._peer[1])
        return {"model": "udp bridge", "address": self.name, "bridge": peer}

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> None:
        """Bind the socket; does not wait for the bridge (the first :meth:`read` does).

        Raises
        ------
        DeviceLost
            if the address cannot be resolved or bound (port in use, no such interface).
        RuntimeError
            if already started.
        """
        if self._sock is not None:
            raise RuntimeError(f"{self.name}: already started")
        try:
            infos = socket.getaddrinfo(self.host, self._port, type=socket.SOCK_DGRAM)
        except socket.gaierror as e:
            raise DeviceLost(f"cannot bind {self.name}: {e.strerror}") from e
        # "localhost" may resolve to ::1 first, while bridges usually send to 127.0.0.1.
        family, _, proto, _, sockaddr = min(infos, key=lambda i: i[0] != socket.AF_INET)
        sock = socket.socket(family, socket.SOCK_DGRAM, proto)
        try:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _SO_RCVBUF_BYTES)
            except OSError:
                pass  # best effort: the default buffer still holds a few hundred packets
            # No SO_REUSEADDR: two recorders on one port would each get part of the packets.
            sock.bind(sockaddr)
        except OSError as e:
            sock.close()
            hint = {
                errno.EADDRINUSE: " (another recorder or program is using this port?)",
                errno.EADDRNOTAVAIL: " (no local interface has this address)",
            }.get(e.errno or 0, "")
            raise DeviceLost(f"cannot bind {self.name}: {e.strerror or e}{hint}") from e
        sock.setblocking(False)
        self._sock = sock
        self._port = int(sock.getsockname()[1])
        self._reset()

    def stop(self) -> None:
        """Send a zero force to the last bridge (newest seq), close the socket.

        Safe to call twice, before :meth:`start` and after errors; never raises for a failed
        send (the bridge's own watchdog must cover a lost packet).
        """
        sock, self._sock = self._sock, None
        if sock is None:
            return
        try:
            if self._peer is not None:
                packet = FORCE.pack(FORCE_MAGIC, self._newest_wire_seq, 0.0, 0.0, 0.0)
                try:
                    sock.sendto(packet, self._peer)
                except OSError:
                    self.stats.bump("send_failed")
        finally:
            sock.close()

    def __enter__(self) -> UdpSource:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- the loop -----------------------------------------------------------------------

    def read(self, t: float) -> DeviceSample:
        """The newest accepted packet as a sample; ``t`` (loop time, s) is ignored.

        The first call waits up to ``first_timeout_s`` after :meth:`start` for the first
        packet; later calls never wait and return the same sample again when nothing newer
        came. ``DeviceSample.seq`` is the packet's seq unwrapped across the u32 wrap-around
        (it keeps increasing; ``seq % 2**32`` is the seq on the wire); ``t_device`` is the
        packet's ``t``; ``buttons`` is the OR over the packets accepted since the previous
        read, so a press shorter than the loop period is not lost (a held button stays set).

        Raises
        ------
        DeviceLost
            when nothing was accepted for ``timeout_s`` (``first_timeout_s`` for the first
            packet), or the socket failed.
        RuntimeError
            before :meth:`start` or after :meth:`stop`.
        """
        sock = self._open_socket()
        now = self._drain(sock)
        if self._newest is None:
            deadline = self._t_start + self.first_timeout_s
            while self._newest is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DeviceLost(self._lost_message(self.first_timeout_s, first=True))
                # Wake on the first datagram rather than polling: the bridge's first packet
                # is used the moment it arrives.
                select.select([sock], [], [], remaining)
                self._drain(sock)
        elif now - self._t_accept > self.timeout_s:
            raise DeviceLost(self._lost_message(self.timeout_s, first=False))
        self._returned_seq = self._newest.seq
        return self._newest

    def send_force(self, force: np.ndarray) -> None:
        """Answer the newest packet, once, with the force (3,) N, device frame, already clamped.

        Does nothing before the first packet, or if the newest packet was already answered.

        Raises
        ------
        ValueError
            if the force is not 3 finite numbers (never sent to a device).
        DeviceLost
            if the network refuses the packet (interface down, ...).
        """
        sock = self._open_socket()
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be 3 finite numbers in N, got {force!r}")
        newest = self._newest
        if newest is None or self._answered_seq == newest.seq:
            return
        packet = FORCE.pack(FORCE_MAGIC, self._newest_wire_seq, *(float(v) for v in f))
        try:
            sock.sendto(packet, self._peer)
        except (BlockingIOError, InterruptedError):
            # Send buffer full: drop this answer rather than block the loop; the next one follows.
            self.stats.bump("send_failed")
            return
        except OSError as e:
            raise DeviceLost(
                f"cannot answer the bridge of {self.name} at {self._peer!r}: {e.strerror or e}"
            ) from e
        self._answered_seq = newest.seq
        self.stats.bump("answered")

    def observe(self, view: OperatorView) -> None:
        """Ignored: a real operator looks at the screen."""

    # -- internals ----------------------------------------------------------------------

    def _open_socket(self) -> socket.socket:
        if self._sock is None:
            raise RuntimeError(f"{self.name}: not started (call start() first) or stopped")
        return self._sock

    def _drain(self, sock: socket.socket) -> float:
        """Take every queued datagram, oldest first; returns the monotonic time used, s."""
        now = time.monotonic()
        for _ in range(_MAX_DRAIN):
            try:
                n, addr = sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionResetError:
                # Windows reports an ICMP "port unreachable" for an earlier answer to a
                # bridge that has gone this way; it is not a packet.
                continue
            except OSError as e:
                if e.errno == errno.EMSGSIZE or getattr(e, "winerror", None) == 10040:
                    self._ignore("malformed")  # Windows: datagram larger than the buffer
                    self._last_malformed = f"more than {len(self._buf)} bytes"
                    continue
                raise DeviceLost(f"{self.name}: receive failed: {e.strerror or e}") from e
            self._handle(n, addr, now)
        return now

    def _ignore(self, key: str) -> None:
        self.stats.bump(key)
        self._ignored[key] = self._ignored.get(key, 0) + 1

    def _handle(self, n: int, addr: Any, now: float) -> None:
        if n != PACKET_SIZE:
            self._last_malformed = f"{n} bytes"
            self._ignore("malformed")
            return
        magic, seq, t, x, y, z, buttons = PACKET.unpack_from(self._buf)
        if magic != PACKET_MAGIC:
            self._last_malformed = f"magic {bytes(magic)!r}"
            self._ignore("malformed")
            return
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self._ignore("non_finite")
            return
        if max(abs(x), abs(y), abs(z)) > MAX_POSITION_M:
            # finite but beyond any device's reach: a broken bridge, not a measurement
            self._ignore("non_finite")
            return
        newest = self._newest
        if newest is None:
            unwrapped = seq
        else:
            delta = serial_delta(seq, self._newest_wire_seq)
            if delta <= 0:
                restarted = (
                    delta < 0 and self.resync_s is not None and now - self._t_accept > self.resync_s
                )
                if not restarted:
                    self._ignore("dropped_old")
                    return
                self.stats.bump("resync")
            # Forward distance mod 2**32 (a large jump after a resync): the unwrapped seq keeps
            # increasing and stays equal to the wire seq modulo 2**32.
            unwrapped = newest.seq + (seq - self._newest_wire_seq) % SEQ_MODULUS
            if self._answered_seq != newest.seq:
                self.stats.bump("superseded")
            if self._returned_seq != newest.seq:
                # The loop never saw that packet: keep its buttons, or a press shorter than
                # the loop period (a "done" click from a 1 kHz bridge) would be lost.
                buttons |= newest.buttons
        self._newest = DeviceSample(
            position=np.array([x, y, z], dtype=float),
            buttons=int(buttons),
            seq=unwrapped,
            t_device=float(t),
        )
        self._newest_wire_seq = seq
        self._peer = addr
        self._t_accept = now
        self._ignored.clear()
        self.stats.bump("accepted")

    def _lost_message(self, waited_s: float, *, first: bool) -> str:
        why = "device bridge not started?" if first else "device bridge gone?"
        msg = f"no packet from {self.name} for {_fmt_s(waited_s)} s: {why}"
        parts = []
        if n := self._ignored.get("malformed", 0):
            parts.append(
                f"{n} malformed (last: {self._last_malformed}; the protocol needs "
                f"{PACKET_SIZE} bytes starting with {PACKET_MAGIC!r})"
            )
        if n := self._ignored.get("dropped_old", 0):
            parts.append(f"{n} with an old or repeated seq (does the bridge increment seq?)")
        if n := self._ignored.get("non_finite", 0):
            parts.append(f"{n} with NaN, Inf or out-of-reach values")
        if parts:
            msg += " Ignored meanwhile: " + ", ".join(parts) + "."
        return msg
