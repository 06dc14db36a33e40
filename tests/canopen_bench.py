"""Hub, emulated drive and host link in threads of the test process (no ROS, no process):
the CANopen stand-in for the quick tier. Unmodified python-can buses over real TCP sockets
(socketcand for the drive and the link)."""
from __future__ import annotations

import threading
import time

from seat_canopen.drive import EDS_PATH, Drive, DriveConfig
from seat_canopen.hub import Hub
from seat_canopen.link import CanopenLink, LinkConfig

__all__ = ["Bench", "wait_until", "said"]


def said(bench: "Bench", text: str) -> bool:
    """The link reported an event containing ``text``."""
    return any(text in t for _lv, t in list(bench.events))


def wait_until(cond, timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.002)


class Bench:
    """The hub, the drive (its own loop in a thread) and, after :meth:`host`, the link.
    ``samples``: every Sample the link assembled; ``events``: its (level, text) events."""

    def __init__(self, tmp_path, rate_hz: float = 250.0, **drive_kw) -> None:
        self.hub = Hub(log_path=str(tmp_path / "bus.asc"))
        self.hub_thread = threading.Thread(target=self.hub.run, daemon=True)
        self.hub_thread.start()
        self.rate_hz = rate_hz
        self.channel = f"socket://127.0.0.1:{self.hub.address[1]}"
        self.scd = f"host=127.0.0.1,port={self.hub.socketcand_address[1]},tcp_tune=true"
        self.drive = Drive(DriveConfig(interface="socketcand", channel="can0",
                                       bus_options=self.scd, rate_hz=rate_hz,
                                       record=str(tmp_path / "drive.json"), **drive_kw))
        self.drive_thread = threading.Thread(target=self.drive.run, daemon=True)
        self.drive_thread.start()
        wait_until(lambda: self.drive.network.bus is not None and len(self.hub.clients) == 1,
                   60)
        self.settle()
        self.samples: list = []
        self.events: list = []
        self.link: CanopenLink | None = None

    def host(self, **kw) -> CanopenLink:
        """The link, opened (heartbeat times 300 ms unless given: the threads of one loaded
        process can be starved for longer than the product's 100 ms)."""
        cfg = dict(interface="socketcand", channel="can0", bus_options=self.scd,
                   eds=EDS_PATH, rate_hz=self.rate_hz, consumer_ms=300, drive_timeout_ms=300)
        cfg.update(kw)
        self.link = CanopenLink(LinkConfig(**cfg), self.samples.append,
                                lambda lv, text: self.events.append((lv, text)))
        self.link.open()
        self.settle()
        return self.link

    def running_host(self, u: float = 0.3, **kw) -> CanopenLink:
        """The link up and enabled, a thread answering every sample with ``u``."""
        link = self.host(**kw)
        link.configure(self.drive.params.ka)
        link.activate()
        link.enable()
        wait_until(lambda: self.samples, 5)
        self._answering = True

        def answer() -> None:
            seen = -1
            while self._answering:
                if self.samples and self.samples[-1].k != seen:
                    seen = self.samples[-1].k
                    link.command(seen, u)
                time.sleep(0.0005)
        self._answer_thread = threading.Thread(target=answer, daemon=True)
        self._answer_thread.start()
        wait_until(lambda: any(abs(x) > 0 for x in self.drive.rec_u), 5)
        return link

    def settle(self) -> None:
        """Until every socketcand client of the hub gets frames (after its handshake)."""
        wait_until(lambda: all(c.ready_at <= time.monotonic() for c in list(self.hub.clients)))

    def step_now(self) -> int:
        """The drive's current sample."""
        with self.drive.lock:
            return self.drive.k

    def close(self) -> None:
        self._answering = False
        if self.link is not None:
            self.link.close()
        self.drive.running = False
        self.drive_thread.join(10)
        self.hub.running = False
        self.hub_thread.join(5)
        self.hub.close()
