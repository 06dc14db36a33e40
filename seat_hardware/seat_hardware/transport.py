"""Links that carry protocol frames: UDP (localhost by default) and serial lines (a real
port or a pty), plus a fault injector for tests and bench demonstrations.

* UDP: one datagram is one frame. The host *connects* its socket to the device's address, so
  datagrams from anyone else are discarded by the kernel. A version 1 device answers the
  address of the last intact frame it received (``learn_peer``), as embedded UDP stacks
  usually do; a version 2 device moves its peer (:meth:`UdpTransport.set_peer`) only on a
  frame that authenticated (:meth:`UdpTransport.recv_from` gives each frame's source).
* Serial: a byte stream in raw mode (8N1, no flow control, no echo, VMIN = VTIME = 0), read
  with non-blocking ``os.read`` and decoded by :class:`~.protocol.FrameDecoder`, which
  resynchronises on the magic after garbage. pyserial is not needed: the port is an ordinary
  file descriptor configured with :mod:`termios`.

Every transport has ``send(data) -> bool``, ``recv(timeout_s) -> list[Frame]``,
``recv_from(timeout_s) -> list[(Frame, source)]``, ``fileno()``, ``close()``, ``describe()``
and ``stats`` (:class:`LinkStats`); ``versions`` says which protocol versions it decodes
(an intact frame of another version is a version error).
"""
from __future__ import annotations

import errno
import math
import os
import random
import select
import socket
import termios
import zlib
from dataclasses import dataclass
from typing import NamedTuple

from .protocol import (HEADER_SIZE, CRC_SIZE, VERSION_V1, DecodeCounters, Frame,
                       FrameDecoder, ProtocolError, unpack)

__all__ = ["LinkStats", "UdpTransport", "SerialTransport", "PtyPair", "open_pty",
           "set_raw", "FaultSpec", "parse_fault", "FaultInjector", "FAULT_KINDS",
           "DEFAULT_PORT", "TransportError"]

#: Default UDP port of the actuator controller.
DEFAULT_PORT = 47500
_RX_CHUNK = 65536


class TransportError(ValueError):
    """A link cannot be opened as configured (names the link and the OS reason)."""


@dataclass
class LinkStats(DecodeCounters):
    """Link statistics: decode counters plus traffic and OS-level errors."""

    frames_tx: int = 0
    bytes_rx: int = 0
    bytes_tx: int = 0
    send_errors: int = 0   # datagrams/bytes the OS refused (peer gone, buffer full)
    recv_errors: int = 0   # e.g. ICMP port unreachable on UDP, EIO on a pty

    def os_error(self, where: str, exc: OSError, send: bool) -> None:
        if send:
            self.send_errors += 1
        else:
            self.recv_errors += 1
        self.last_error = f"{where}: {exc.strerror or exc}"


def _wait_readable(fd: int, timeout_s: float) -> bool:
    if timeout_s <= 0:
        r, _, _ = select.select([fd], [], [], 0)
    else:
        r, _, _ = select.select([fd], [], [], timeout_s)
    return bool(r)


class UdpTransport:
    """Frames over UDP datagrams.

    Parameters
    ----------
    local : (str, int)
        Address to bind: host and port (0 = any free port).
    remote : (str, int), optional
        Peer to connect to (host side). Without it, ``learn_peer`` makes the transport answer
        whoever sent the last intact frame (device side).
    learn_peer : bool, optional
        Device side: adopt the source of each intact frame as the peer (version 1).
    versions : tuple of int, optional
        Protocol versions decoded (default: version 1).

    Raises
    ------
    TransportError
        When the socket cannot be bound or connected.
    """

    def __init__(self, local: tuple[str, int] = ("127.0.0.1", 0),
                 remote: tuple[str, int] | None = None, learn_peer: bool = False,
                 versions: tuple = (VERSION_V1,)) -> None:
        self.stats = LinkStats()
        self.versions = tuple(versions)
        self.learn_peer = learn_peer
        self.peer: tuple[str, int] | None = None
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(local)
            if remote is not None:
                s.connect(remote)
                self.peer = remote
        except OSError as exc:
            s.close()
            what = f"bind {local[0]}:{local[1]}" if remote is None else \
                f"udp {local[0]}:{local[1]} -> {remote[0]}:{remote[1]}"
            raise TransportError(f"cannot open {what}: {exc.strerror or exc}") from None
        s.setblocking(False)
        self._connected = remote is not None
        self.sock = s
        self.local = s.getsockname()

    def describe(self) -> str:
        peer = f" -> {self.peer[0]}:{self.peer[1]}" if self.peer else ""
        return f"udp {self.local[0]}:{self.local[1]}{peer}"

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        """Send one frame; False (counted) when there is no peer or the OS refuses."""
        st = self.stats
        try:
            if self._connected:
                self.sock.send(data)
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
            else:
                return False
        except OSError as exc:
            st.os_error("send", exc, True)
            return False
        st.frames_tx += 1
        st.bytes_tx += len(data)
        return True

    def send_raw(self, data: bytes) -> bool:
        """Send bytes that are not a frame (fault injection); not counted as a frame."""
        try:
            if self._connected:
                self.sock.send(data)
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
            return True
        except OSError:
            return False

    def send_to(self, data: bytes, addr) -> bool:
        """Send one frame to ``addr`` without changing the peer (a device's answer to a
        frame it did not accept); False when the OS refuses."""
        if self._connected or addr is None:
            return False
        try:
            self.sock.sendto(data, addr)
        except OSError as exc:
            self.stats.os_error("send", exc, True)
            return False
        self.stats.frames_tx += 1
        self.stats.bytes_tx += len(data)
        return True

    def set_peer(self, addr) -> None:
        """Send from now on to ``addr`` (a device, after a frame from there authenticated)."""
        if not self._connected and addr is not None:
            self.peer = addr

    def recv(self, timeout_s: float = 0.0) -> list[Frame]:
        """Intact frames received within ``timeout_s`` [s] (all pending ones; maybe none)."""
        return [f for f, _a in self.recv_from(timeout_s)]

    def recv_from(self, timeout_s: float = 0.0) -> list:
        """Like :meth:`recv`, each frame with its source address ``(host, port)``."""
        out: list = []
        if not _wait_readable(self.sock.fileno(), timeout_s):
            return out
        st = self.stats
        while True:
            try:
                data, addr = self.sock.recvfrom(_RX_CHUNK)
            except BlockingIOError:
                return out
            except OSError as exc:           # ECONNREFUSED: the peer's port is closed
                st.os_error("recv", exc, False)
                return out
            st.bytes_rx += len(data)
            try:
                frame = unpack(data, self.versions)
            except ProtocolError as exc:
                st.count(exc)
                continue
            st.frames += 1
            if self.learn_peer:
                self.peer = addr
            out.append((frame, addr))

    def close(self) -> None:
        self.sock.close()


def set_raw(fd: int, baud: int = 0) -> None:
    """Put a tty in raw 8N1 mode, no flow control, non-blocking reads (VMIN = VTIME = 0).

    ``baud`` > 0 sets the line speed (a ``termios.B<baud>`` constant must exist).
    """
    attr = termios.tcgetattr(fd)
    iflag, oflag, cflag, lflag, ispeed, ospeed, cc = attr
    iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP
               | termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON
               | termios.IXOFF | termios.IXANY)
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG
               | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB
               | getattr(termios, "CRTSCTS", 0))
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    cc = list(cc)
    cc[termios.VMIN] = 0
    cc[termios.VTIME] = 0
    if baud:
        speed = getattr(termios, f"B{int(baud)}", None)
        if speed is None:
            raise TransportError(f"unsupported baud rate {baud}")
        ispeed = ospeed = speed
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, ispeed, ospeed, cc])


class SerialTransport:
    """Frames over a serial byte stream (a tty device path, or an open descriptor).

    Parameters
    ----------
    device : str, optional
        Path of the tty (``/dev/ttyUSB0``, ``/dev/ttyACM0``, a pty slave such as
        ``/dev/pts/5``). Opened non-blocking, without becoming the controlling tty.
    fd : int, optional
        An open descriptor instead of a path (e.g. a pty master); the transport owns it.
    baud : int, optional
        Line speed [baud]; 0 (default) leaves it unchanged (pty, USB CDC-ACM).
    configure : bool, optional
        Put the line in raw mode (default True; a pty master is configured via its slave).
    versions : tuple of int, optional
        Protocol versions decoded (default: version 1).

    Raises
    ------
    TransportError
        When the device cannot be opened or configured.
    """

    def __init__(self, device: str | None = None, fd: int | None = None, baud: int = 0,
                 configure: bool = True, versions: tuple = (VERSION_V1,)) -> None:
        if (device is None) == (fd is None):
            raise TransportError("give exactly one of device or fd")
        self.stats = LinkStats()
        self.versions = tuple(versions)
        self.decoder = FrameDecoder(self.stats, self.versions)
        self.device = device or f"fd {fd}"
        if device is not None:
            try:
                fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            except OSError as exc:
                raise TransportError(f"cannot open serial device {device!r}: "
                                     f"{exc.strerror or exc}") from None
        else:
            os.set_blocking(fd, False)
        self.fd = fd
        if configure:
            try:
                set_raw(fd, baud)
            except (termios.error, OSError) as exc:
                os.close(fd)
                raise TransportError(f"cannot configure serial device {self.device!r}: "
                                     f"{exc}") from None

    def describe(self) -> str:
        return f"serial {self.device}"

    def fileno(self) -> int:
        return self.fd

    def _write(self, data: bytes) -> bool:
        view = memoryview(data)
        tries = 0
        while view:
            try:
                n = os.write(self.fd, view)
                view = view[n:]
            except BlockingIOError:
                tries += 1
                if tries > 3:
                    raise
                select.select([], [self.fd], [], 0.0005)
        return True

    def send(self, data: bytes) -> bool:
        """Write one frame; False (counted) when the line does not take it in ~2 ms."""
        st = self.stats
        try:
            self._write(data)
        except OSError as exc:
            st.os_error("write", exc, True)
            return False
        st.frames_tx += 1
        st.bytes_tx += len(data)
        return True

    def send_raw(self, data: bytes) -> bool:
        try:
            return self._write(data)
        except OSError:
            return False

    def send_to(self, data: bytes, addr) -> bool:
        """A serial line has one peer: the same as :meth:`send`."""
        return self.send(data)

    def set_peer(self, addr) -> None:
        """A serial line has one peer: nothing to change."""

    def recv_from(self, timeout_s: float = 0.0) -> list:
        """:meth:`recv`, each frame with source None (a serial line has one peer)."""
        return [(f, None) for f in self.recv(timeout_s)]

    def recv(self, timeout_s: float = 0.0) -> list[Frame]:
        """Intact frames decoded from what arrived within ``timeout_s`` [s]."""
        if not _wait_readable(self.fd, timeout_s):
            return []
        chunks = []
        while True:
            try:
                data = os.read(self.fd, _RX_CHUNK)
            except BlockingIOError:
                break
            except OSError as exc:          # EIO: the other side of a pty is closed
                self.stats.os_error("read", exc, False)
                if exc.errno == errno.EIO and timeout_s > 0:
                    select.select([], [], [], timeout_s)   # do not spin on a dead line
                break
            if not data:
                break
            chunks.append(data)
        if not chunks:
            return []
        data = b"".join(chunks)
        self.stats.bytes_rx += len(data)
        return self.decoder.feed(data)

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


class PtyPair(NamedTuple):
    """A pseudo-terminal: ``master`` and ``slave`` descriptors and the slave's path."""

    master: int
    slave: int
    path: str


def open_pty(link: str | None = None) -> PtyPair:
    """Open a pty in raw mode (a virtual serial line), optionally symlinked at ``link``.

    The caller keeps ``slave`` open so the line settings persist while the other end
    re-opens ``path``.
    """
    master, slave = os.openpty()
    set_raw(slave)
    path = os.ttyname(slave)
    if link:
        try:
            if os.path.islink(link):
                os.unlink(link)
            os.symlink(path, link)
        except OSError as exc:
            os.close(master)
            os.close(slave)
            raise TransportError(f"cannot link {link!r} to {path}: {exc.strerror}") from None
    return PtyPair(master, slave, path)


# ------------------------------------------------------------------------------- faults
FAULT_KINDS = ("drop", "corrupt", "reorder", "garbage", "tamper")


class FaultSpec(NamedTuple):
    """One injected fault: ``kind`` with ``probability`` per frame, from ``start_s`` to
    ``end_s`` [s] of the owner's clock (the emulator's sample time)."""

    kind: str
    probability: float
    start_s: float = 0.0
    end_s: float = math.inf


def parse_fault(text: str) -> FaultSpec:
    """``KIND:PROB[:START_S[:END_S]]``, e.g. ``corrupt:0.3:1.5:2.0``.

    Raises
    ------
    ValueError
        One line naming the bad part.
    """
    parts = text.split(":")
    if not 2 <= len(parts) <= 4:
        raise ValueError(f"fault {text!r}: expected KIND:PROB[:START_S[:END_S]]")
    kind = parts[0]
    if kind not in FAULT_KINDS:
        raise ValueError(f"fault {text!r}: unknown kind {kind!r} (one of "
                         f"{', '.join(FAULT_KINDS)})")
    try:
        vals = [float(p) for p in parts[1:]]
    except ValueError:
        raise ValueError(f"fault {text!r}: probability and times must be numbers") from None
    prob = vals[0]
    start = vals[1] if len(vals) > 1 else 0.0
    end = vals[2] if len(vals) > 2 else math.inf
    if not 0.0 <= prob <= 1.0:
        raise ValueError(f"fault {text!r}: probability must be in [0, 1], got {prob:g}")
    if not (start >= 0.0 and end > start):
        raise ValueError(f"fault {text!r}: need 0 <= START_S < END_S, got {start:g}, {end:g}")
    return FaultSpec(kind, prob, start, end)


class FaultInjector:
    """Wraps a transport's ``send`` and damages frames on purpose.

    ``drop`` discards the frame; ``corrupt`` flips one bit of the payload or the CRC (the
    receiver sees a CRC error); ``reorder`` holds the frame back and sends it after the next
    one (the receiver sees a gap, then a late frame); ``garbage`` sends 1-40 random bytes
    first (a stream must resynchronise; on UDP a malformed datagram); ``tamper`` sends,
    before the frame, a copy with one payload bit flipped and the CRC recomputed (a forger
    altering frames in flight: the CRC alone would pass it, only a MAC refuses it). Set
    ``now_s`` [s] before each send; counts are in ``injected``.
    """

    def __init__(self, transport, faults, seed: int = 0) -> None:
        self.transport = transport
        self.faults = tuple(faults)
        self.rng = random.Random(seed)
        self.now_s = 0.0
        self.injected = {k: 0 for k in FAULT_KINDS}
        self._held: bytes | None = None

    def __getattr__(self, name):      # recv, fileno, close, stats, describe ...
        return getattr(self.transport, name)

    def _active(self, kind: str) -> float:
        p = 0.0
        for f in self.faults:
            if f.kind == kind and f.start_s <= self.now_s < f.end_s:
                p = max(p, f.probability)
        return p

    def send(self, data: bytes) -> bool:
        rng = self.rng
        if not self.faults:
            return self.transport.send(data)
        p = self._active("garbage")
        if p and rng.random() < p:
            self.injected["garbage"] += 1
            self.transport.send_raw(bytes(rng.randrange(256) for _ in range(rng.randint(1, 40))))
        p = self._active("tamper")
        if p and rng.random() < p and len(data) > HEADER_SIZE + CRC_SIZE:
            self.injected["tamper"] += 1
            length = int.from_bytes(data[4:6], "little")
            b = bytearray(data[:-CRC_SIZE])
            b[HEADER_SIZE + rng.randrange(max(length, 1))] ^= 1 << rng.randrange(8)
            self.transport.send(bytes(b) + zlib.crc32(b).to_bytes(4, "little"))
        p = self._active("drop")
        if p and rng.random() < p:
            self.injected["drop"] += 1
            return True
        p = self._active("corrupt")
        if p and rng.random() < p:
            self.injected["corrupt"] += 1
            b = bytearray(data)
            i = rng.randrange(HEADER_SIZE, len(b)) if len(b) > HEADER_SIZE + CRC_SIZE else 0
            b[i] ^= 1 << rng.randrange(8)
            data = bytes(b)
        if self._held is not None:
            ok = self.transport.send(data)
            self.transport.send(self._held)
            self._held = None
            return ok
        p = self._active("reorder")
        if p and rng.random() < p:
            self.injected["reorder"] += 1
            self._held = data
            return True
        return self.transport.send(data)
