"""python-can bus configuration shared by the driver and the emulated drive (no ROS).

The bus is python-can's own configuration: ``interface``, ``channel``, ``bitrate`` and any
further keyword of that interface as ``KEY=VALUE,...`` (numbers and true/false converted).
On a bench: ``socketcan`` / ``can0``, or ``slcan`` / ``/dev/ttyACM0`` for a USB adapter.
Through the hub: ``socketcand`` / ``can0`` with ``host=127.0.0.1,port=PORT,tcp_tune=true``,
or ``slcan`` / ``socket://127.0.0.1:PORT``.
"""
from __future__ import annotations

import logging
import threading

import can

# python-can's socketcand client logs every frame split across two TCP reads; it then
# waits for the rest, as it should: not worth a line per frame
logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

__all__ = ["parse_bus_options", "bus_kwargs", "CountingBus", "BusErrorWatch", "set_rt_priority"]


def set_rt_priority(priority: int) -> str:
    """SCHED_FIFO ``priority`` for the calling thread (and the threads it starts later);
    returns "" or why it was not applied (one line). 0: nothing."""
    import os
    if priority <= 0:
        return ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return f"rt priority {priority} not applied ({exc}); normal scheduling"
    return ""


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text, 0) if conv is int else conv(text)
        except ValueError:
            pass
    return text


def parse_bus_options(text: str) -> dict:
    """``"host=127.0.0.1,port=29536,tcp_tune=true"`` -> keyword arguments of can.Bus.

    Raises ValueError naming the bad item."""
    out: dict = {}
    for item in (i.strip() for i in text.split(",")):
        if not item:
            continue
        k, sep, v = item.partition("=")
        if not sep or not k.strip():
            raise ValueError(f"bus option {item!r}: expected KEY=VALUE")
        out[k.strip()] = _value(v.strip())
    return out


def bus_kwargs(interface: str, channel: str, bitrate: int, options: dict) -> dict:
    """Keyword arguments of :class:`can.Bus` (socketcand takes no bitrate: its daemon's
    interface has one)."""
    kw = dict(interface=interface, channel=channel, **options)
    if interface != "socketcand" and bitrate:
        kw["bitrate"] = int(bitrate)
    return kw


class CountingBus(can.BusABC):
    """A python-can bus that counts what it sends and receives (frames, by COB-ID class),
    delegating everything to the real bus: the driver's own count of the bus traffic, to
    compare with the bus log."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(channel=getattr(bus, "channel", None))
        self._bus = bus
        self.channel_info = getattr(bus, "channel_info", "")
        self.tx = 0
        self.rx = 0
        self.tx_errors = 0
        self.last_error = ""
        self._lock_tx = threading.Lock()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send through the real bus; a socket error (the other end gone: python-can's
        TCP interfaces raise OSError) becomes :class:`can.CanOperationError`."""
        with self._lock_tx:
            try:
                self._bus.send(msg, timeout)
            except can.CanError as exc:
                self.tx_errors += 1
                self.last_error = str(exc)
                raise
            except OSError as exc:
                self.tx_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                raise can.CanOperationError(self.last_error) from None
            self.tx += 1

    def _recv_internal(self, timeout):
        msg = self._bus.recv(timeout)
        if msg is not None:
            self.rx += 1
        return msg, False

    def shutdown(self) -> None:
        if not self._is_shutdown:
            super().shutdown()
            self._bus.shutdown()

    def fileno(self) -> int:
        return self._bus.fileno()

    @property
    def state(self):
        return self._bus.state


class BusErrorWatch(can.Listener):
    """A listener that only reports the bus going away (the notifier's receive failed) to
    ``on_error(exc)``: for the driver's link and the emulated drive alike."""

    def __init__(self, on_error) -> None:
        self._on_error = on_error

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        self._on_error(exc)
