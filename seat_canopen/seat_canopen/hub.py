"""The stand-in for the CAN wire: ``python -m seat_canopen.hub`` (no ROS).

A TCP server that speaks the slcan (Lawicel) line protocol to each client, so an unmodified
python-can ``slcan`` bus with ``channel="socket://127.0.0.1:PORT"`` is a node on this bus,
as it would be on a USB-CAN adapter. Every frame a client sends is forwarded to every other
client, in arrival order, as a CAN controller would see it on the wire (the sender does not
get its own frame back). Adapter commands (``O``, ``C``, ``S8``, ``V`` ...) are answered
with the OK byte ``\\r`` and not forwarded.

Every frame on the bus (what the receivers got, after the fault injector) is written with
python-can's :class:`can.Logger` (``.asc``/``.blf``: Vector; ``.log``: candump), readable
by python-can's readers and CAN tools. A frame injected by the hub (a babbling node) is on
the bus too and logged.

Fault injector (:mod:`.faults`): drop, delay, corrupt, truncate (a frame of the wrong
length), duplicate, a babbling node and bus-off, given at start (``--fault``, repeatable)
or at run time on the control port: one JSON object per line, ``{"add": "drop:1:id=0x701"}``,
``{"clear": true}``, ``{"stats": true}``; each line is answered with a JSON line of the
hub's counters.

Prints ``listening on slcan tcp 127.0.0.1:PORT, control 127.0.0.1:PORT`` once it accepts
clients. Exit codes: 0 on SIGINT/SIGTERM (the log is closed and complete); 2 bad arguments.
"""
from __future__ import annotations

import argparse
import heapq
import json
import selectors
import signal
import socket
import sys
import time

import can

from .bus import set_rt_priority
from .faults import FaultInjector, FaultSpec, parse_fault

__all__ = ["Hub", "parse_slcan", "format_slcan", "main"]

_FRAME_START = b"tTrR"


def parse_slcan(line: bytes) -> can.Message | None:
    """One slcan line (without its ``\\r``) -> a :class:`can.Message`, or None if it is an
    adapter command or malformed."""
    if not line or line[0] not in _FRAME_START:
        return None
    try:
        ext = line[0] in b"TR"
        n = 8 if ext else 3
        can_id = int(line[1:1 + n], 16)
        dlc = int(line[1 + n:2 + n])
        rtr = line[0] in b"rR"
        data = b"" if rtr else bytes.fromhex(line[2 + n:2 + n + 2 * dlc].decode())
        if dlc > 8 or (not rtr and len(data) != dlc):
            return None
    except ValueError:
        return None
    return can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=rtr,
                       dlc=dlc, data=data)


def format_slcan(msg: can.Message) -> bytes:
    """A :class:`can.Message` -> its slcan line, ``\\r`` included."""
    if msg.is_extended_id:
        head = ("R" if msg.is_remote_frame else "T") + f"{msg.arbitration_id:08X}"
    else:
        head = ("r" if msg.is_remote_frame else "t") + f"{msg.arbitration_id:03X}"
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return f"{head}{msg.dlc}{body}\r".encode()


def parse_socketcand(body: bytes) -> can.Message | None:
    """The inside of a socketcand ``< send ID DLC B0 B1 ... >`` message -> a frame, or None."""
    parts = body.split()
    try:
        if len(parts) < 3 or parts[0] != b"send":
            return None
        dlc = int(parts[2], 16)
        data = bytes(int(x, 16) for x in parts[3:3 + dlc])
        if dlc > 8 or len(data) != dlc:
            return None
        return can.Message(arbitration_id=int(parts[1], 16), is_extended_id=len(parts[1]) > 3,
                           dlc=dlc, data=data)
    except ValueError:
        return None


def format_socketcand(msg: can.Message) -> bytes:
    """A frame -> socketcand's rawmode ``< frame ID SECONDS DATA >``."""
    cid = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"< frame {cid} {msg.timestamp:.6f} {bytes(msg.data).hex().upper()} >".encode()


#: a socketcand client gets frames this long after its ``rawmode`` was acknowledged [s]:
#: python-can's client reads each handshake answer with one recv() and compares it whole
_SOCKETCAND_SETTLE_S = 0.05


class _Client:
    __slots__ = ("sock", "name", "inbuf", "out", "held", "frames_in", "frames_out",
                 "socketcand", "ready_at", "writing")

    def __init__(self, sock: socket.socket, name: str, socketcand: bool) -> None:
        self.sock, self.name = sock, name
        self.inbuf = bytearray()
        self.out = bytearray()
        self.held = bytearray()       # socketcand: frames until its handshake has settled
        self.frames_in = 0            # frames it put on the bus
        self.frames_out = 0           # frames of the others handed to its socket
        self.writing = False          # registered for EVENT_WRITE (its buffer is not empty)
        self.socketcand = socketcand
        self.ready_at = 0.0 if not socketcand else float("inf")


class Hub:
    """The bus: clients, the fault injector, the log and the counters. :meth:`run` serves
    until :attr:`running` is cleared.

    ``log_path``: the bus log ("" = none); ``faults``: :class:`FaultSpec` list active from
    the start; times [s] count from the hub's start.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, control_port: int = 0,
                 log_path: str = "", faults: tuple[FaultSpec, ...] = (),
                 fault_seed: int = 0, socketcand_port: int = 0) -> None:
        self.sel = selectors.DefaultSelector()
        self.srv = self._listen(host, port)
        self.scd = self._listen(host, socketcand_port)
        self.ctl = self._listen(host, control_port)
        self.sel.register(self.srv, selectors.EVENT_READ, "accept")
        self.sel.register(self.scd, selectors.EVENT_READ, "accept_scd")
        self.sel.register(self.ctl, selectors.EVENT_READ, "accept_ctl")
        self.t0 = time.monotonic()
        self.faults = FaultInjector(faults, fault_seed)
        self.log = can.Logger(log_path) if log_path else None
        self.log_path = log_path
        self.clients: list[_Client] = []
        self.gone: list[dict] = []    # the counters of each client that left
        self._dirty: dict[_Client, None] = {}   # clients with frames to send, in order
        self.ctl_clients: dict[socket.socket, bytearray] = {}
        self._pending: list[tuple[float, int, _Client | None, can.Message]] = []
        self._n = 0
        self.running = True
        self.c = dict(frames_rx=0, frames_bus=0, frames_logged=0, commands=0, malformed=0,
                      clients=0, disconnects=0)

    @staticmethod
    def _listen(host: str, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        s.listen(16)
        s.setblocking(False)
        return s

    @property
    def address(self) -> tuple[str, int]:
        return self.srv.getsockname()[:2]

    @property
    def socketcand_address(self) -> tuple[str, int]:
        return self.scd.getsockname()[:2]

    @property
    def control_address(self) -> tuple[str, int]:
        return self.ctl.getsockname()[:2]

    def now_s(self) -> float:
        """Hub time [s] since its start (the fault windows' clock)."""
        return time.monotonic() - self.t0

    # ------------------------------------------------------------------ frames
    def _on_frame(self, src: _Client | None, msg: can.Message) -> None:
        """A frame a client (or the babbling node, src None) puts on the bus."""
        self.c["frames_rx"] += 1
        for delay_s, out in self.faults.apply(msg, self.now_s()):
            if delay_s > 0:
                self._n += 1
                heapq.heappush(self._pending, (time.monotonic() + delay_s, self._n, src, out))
            else:
                self._deliver(src, out)

    def _deliver(self, src: _Client | None, msg: can.Message) -> None:
        if self.faults.bus_off(self.now_s()):
            self.faults.injected["busoff_lost"] += 1
            return
        msg.timestamp = time.time()
        line = scd = None
        now = time.monotonic()
        for c in self.clients:
            if c is not src:
                if c.socketcand:
                    scd = scd or format_socketcand(msg)
                    c.frames_out += 1
                    if now < c.ready_at:      # held until its handshake has settled
                        c.held += scd
                        continue
                    c.out += scd
                else:
                    line = line or format_slcan(msg)
                    c.out += line
                    c.frames_out += 1
                self._dirty[c] = None          # sent once this read's frames are all in
        self.c["frames_bus"] += 1
        if self.log is not None:
            self.log.on_message_received(msg)
            self.c["frames_logged"] += 1

    def _flush(self, c: _Client) -> None:
        if c.out:
            try:
                n = c.sock.send(c.out)
                del c.out[:n]
            except BlockingIOError:
                pass
            except OSError:
                self._drop(c)
                return
        writing = bool(c.out)
        if writing != c.writing:                # only when the write interest changes
            c.writing = writing
            ev = selectors.EVENT_READ | (selectors.EVENT_WRITE if writing else 0)
            try:
                self.sel.modify(c.sock, ev, c)
            except (KeyError, ValueError):
                pass

    def _flush_dirty(self) -> None:
        """Send what the frames just forwarded put in each client's buffer: one send per
        client and read, not one per frame."""
        dirty, self._dirty = self._dirty, {}
        for c in dirty:
            if c in self.clients:
                self._flush(c)

    # ------------------------------------------------------------------ clients
    def _accept(self, srv: socket.socket, control: bool, socketcand: bool = False) -> None:
        sock, addr = srv.accept()
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
        if control:
            self.ctl_clients[sock] = bytearray()
            self.sel.register(sock, selectors.EVENT_READ, "ctl")
            return
        c = _Client(sock, f"{addr[0]}:{addr[1]}", socketcand)
        self.clients.append(c)
        self.c["clients"] += 1
        self.sel.register(sock, selectors.EVENT_READ, c)
        if socketcand:
            c.out += b"< hi >"
            self._flush(c)

    def _drop(self, c: _Client) -> None:
        if c in self.clients:
            self.clients.remove(c)
            self.c["disconnects"] += 1
            self.gone.append(dict(name=c.name, frames_in=c.frames_in,
                                  frames_out=c.frames_out, unsent_bytes=len(c.out)))
            try:
                self.sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
            c.sock.close()

    def _read(self, c: _Client) -> None:
        try:
            data = c.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(c)
            return
        # acknowledge at once: the clients' sockets keep Nagle's algorithm on (pyserial's
        # socket:// sets no TCP_NODELAY), which holds a client's next frame until the last
        # one is acknowledged, and a delayed ACK is 40 ms on Linux
        c.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
        buf = c.inbuf
        buf += data
        if c.socketcand:
            self._read_socketcand(c, buf)
            return
        while True:
            i = buf.find(b"\r")
            if i < 0:
                break
            line = bytes(buf[:i])
            del buf[:i + 1]
            if line and line[0] in _FRAME_START:
                msg = parse_slcan(line)
                if msg is None:
                    self.c["malformed"] += 1
                    continue
                c.frames_in += 1
                self._on_frame(c, msg)
            else:
                self.c["commands"] += 1      # adapter command: OK, not on the bus
                c.out += b"\r"
                self._flush(c)

    def _read_socketcand(self, c: _Client, buf: bytearray) -> None:
        while True:
            i, j = buf.find(b"<"), buf.find(b">")
            if i < 0 or j < 0:
                if i < 0:
                    buf.clear()
                break
            body = bytes(buf[i + 1:j]).strip()
            del buf[:j + 1]
            if body.startswith(b"send "):
                msg = parse_socketcand(body)
                if msg is None:
                    self.c["malformed"] += 1
                    continue
                c.frames_in += 1
                self._on_frame(c, msg)
            else:                            # open CHANNEL, rawmode, ...: acknowledged
                self.c["commands"] += 1
                c.out += b"< ok >"
                if body == b"rawmode":
                    c.ready_at = time.monotonic() + _SOCKETCAND_SETTLE_S
                self._flush(c)

    def _control(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(4096)
        except OSError:
            data = b""
        if not data:
            self.sel.unregister(sock)
            self.ctl_clients.pop(sock, None)
            sock.close()
            return
        buf = self.ctl_clients[sock]
        buf += data
        while b"\n" in buf:
            i = buf.index(b"\n")
            line, rest = bytes(buf[:i]), buf[i + 1:]
            buf[:] = rest
            sock.sendall((json.dumps(self.command(line.decode(errors="replace")))
                          + "\n").encode())

    def command(self, line: str) -> dict:
        """A control-port line (JSON) -> the answer: the counters, or ``error``."""
        try:
            req = json.loads(line) if line.strip() else {}
            if not isinstance(req, dict):
                raise ValueError("expected a JSON object")
            if req.get("clear"):
                self.faults.clear()
            if "add" in req:
                self.faults.add(parse_fault(str(req["add"]), self.now_s()))
        except ValueError as exc:
            return {"error": str(exc)}
        return self.stats()

    def stats(self) -> dict:
        out = dict(self.c, injected=dict(self.faults.injected), t_s=round(self.now_s(), 6),
                   faults=[f.text for f in self.faults.specs],
                   clients_now=[c.name for c in self.clients],
                   client_frames=[dict(name=c.name, frames_in=c.frames_in,
                                       frames_out=c.frames_out)
                                  for c in self.clients] + self.gone)
        return out

    # ------------------------------------------------------------------ loop
    def run(self) -> None:
        while self.running:
            timeout = 0.05
            now = time.monotonic()
            while self._pending and self._pending[0][0] <= now:
                _t, _n, src, msg = heapq.heappop(self._pending)
                self._deliver(src, msg)
            self._flush_dirty()
            if self._pending:
                timeout = min(timeout, max(0.0, self._pending[0][0] - now))
            for c in self.clients:
                if c.socketcand and c.ready_at:
                    if now >= c.ready_at:
                        c.ready_at = 0.0
                        c.out += c.held
                        c.held.clear()
                        self._flush(c)
                    else:
                        timeout = min(timeout, c.ready_at - now)
            for msg in self.faults.babble(self.now_s()):
                self._on_frame(None, msg)
            self._flush_dirty()
            if self.faults.babbling:
                timeout = min(timeout, self.faults.babble_period_s)
            for key, ev in self.sel.select(timeout):
                d = key.data
                if d == "accept":
                    self._accept(self.srv, False)
                elif d == "accept_scd":
                    self._accept(self.scd, False, socketcand=True)
                elif d == "accept_ctl":
                    self._accept(self.ctl, True)
                elif d == "ctl":
                    self._control(key.fileobj)
                else:
                    if ev & selectors.EVENT_READ:
                        self._read(d)
                        self._flush_dirty()
                    if ev & selectors.EVENT_WRITE and d in self.clients:
                        self._flush(d)

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c)
        for s in list(self.ctl_clients):
            s.close()
        self.srv.close()
        self.scd.close()
        self.ctl.close()
        if self.log is not None:
            self.log.stop()
            self.log = None


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        print(f"ERROR: can hub: {message}", file=sys.stderr, flush=True)
        raise SystemExit(2)


def _fault_item(text: str) -> FaultSpec:
    try:
        return parse_fault(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="python -m seat_canopen.hub",
                description="CAN bus stand-in: slcan over TCP between clients, fault "
                            "injector, bus log (no ROS).")
    p.add_argument("--host", default="127.0.0.1", help="address to bind [127.0.0.1]")
    p.add_argument("--port", type=int, default=0, help="slcan port, 0 = any free [0]")
    p.add_argument("--socketcand-port", type=int, default=0,
                   help="socketcand (rawmode) port, 0 = any free [0]")
    p.add_argument("--control-port", type=int, default=0,
                   help="control port (JSON lines), 0 = any free [0]")
    p.add_argument("--log", default="", help="bus log file: .asc, .blf or .log (candump)")
    p.add_argument("--fault", dest="faults", type=_fault_item, action="append", default=[],
                   metavar="SPEC", help="KIND[:PROB[:START_S[:END_S]]][:KEY=VALUE,...], kind "
                   "drop|delay|corrupt|truncate|duplicate|babble|busoff (docs/hardware.md; "
                   "repeatable)")
    p.add_argument("--fault-seed", type=int, default=0)
    p.add_argument("--summary", default="", help="write the final counters to this JSON file")
    p.add_argument("--rt-priority", type=int, default=0,
                   help="SCHED_FIFO priority (the wire does not wait for the scheduler), "
                        "0 = off")
    a = p.parse_args(argv)
    why = set_rt_priority(a.rt_priority)
    if why:
        print(f"can hub: {why}", flush=True)
    try:
        hub = Hub(a.host, a.port, a.control_port, a.log, tuple(a.faults), a.fault_seed,
                  a.socketcand_port)
    except (OSError, ValueError) as exc:
        print(f"ERROR: can hub: {exc}", file=sys.stderr, flush=True)
        return 2

    def _stop(*_):
        hub.running = False

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    h, port = hub.address
    print(f"can hub: listening on slcan tcp {h}:{port}, socketcand tcp {h}:"
          f"{hub.socketcand_address[1]}, control {h}:{hub.control_address[1]}; log "
          f"{a.log or 'none'}", flush=True)
    try:
        hub.run()
    finally:
        s = hub.stats()
        hub.close()
        print("can hub: summary " + json.dumps(s, sort_keys=True), flush=True)
        if a.summary:
            with open(a.summary, "w") as fh:
                json.dump(s, fh, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
