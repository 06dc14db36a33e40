"""The CANopen driver's logic behind the simulator's topics (no rclpy).

:class:`CanopenDriver` joins the host link (:class:`.link.CanopenLink`: the bus, the CiA 402
bring-up, SYNC) to the device rules of the simulator (:class:`seat_sim.device.CommandRules`:
which command is taken) and to the sample grid of the graph: sample k of the drive is
published with stamp ``stamp0 + k dt``, its sensors first, the state last, and the record of
step k -> k+1 (``/seat/applied``: the torque the drive reports it applied over that step,
0x6074, as u) with the stamp of state k, as the simulator does. Commands are taken only
from the pinned controller (:class:`seat_common.publisher_pin.PublisherPin`, as the
simulator and the actuator driver): a stranger's are refused by the rules, counted
``foreign_publisher``, and the step's record says so. The ROS node
(:mod:`seat_canopen.nodes.canopen_driver_node`) implements :class:`DriverPort`.

Lockstep: the link sends the next SYNC only once the controller has answered the newest
sample (the drive steps only on SYNC), and every ``LOCKSTEP_FLUSH_STEPS`` samples only once
the reliable readers have caught up.
"""
from __future__ import annotations

import threading
import time
from typing import Protocol

from seat_common.interfaces import (APPLIED_FOREIGN, APPLIED_FRESH, APPLIED_HELD,
                                    APPLIED_INACTIVE, APPLIED_PASSIVE, TOPICS)
from seat_common.loop import LatencyRing
from seat_common.publisher_pin import PublisherPin
from seat_sim.device import WINDOW_SAMPLES, CommandRules, sample_of_stamp

from .link import SW_DEADLINE, SW_HELD, CanopenLink, LinkConfig, LinkError, Sample

__all__ = ["DriverPort", "CanopenDriver", "applied_reason", "LinkError"]

FLUSH_STEPS = 250            # lockstep: readers caught up every this many samples
_LAT_RING = WINDOW_SAMPLES


class DriverPort(Protocol):
    """What the driver needs from its adapter (the node)."""

    def publish_sample(self, k: int, sec: int, nsec: int, s: Sample) -> None:
        """Sample k's sensors, then its state (``s.state`` None: a real seat)."""

    def publish_applied(self, k: int, sec: int, nsec: int, u: float, why: int,
                        age: int) -> None:
        """The record of step k -> k+1 (stamp of state k)."""

    def publish_clock(self, sec: int, nsec: int) -> None:
        """Lockstep: /clock."""

    def flush_readers(self) -> bool:
        """Wait for the reliable readers; True if one did not catch up in time."""

    def graph_ready(self) -> str:
        """What the drive still waits for in the graph ("" = nothing)."""

    def event(self, level: str, text: str) -> None:
        """A log line ("INFO", "WARN", "ERROR")."""

    def drive_complete(self) -> None:
        """The drive reached its length: the node ends."""

    def fail(self, text: str) -> None:
        """The bus is gone: the node ends with an error (``text``: one line)."""


def applied_reason(active: bool, passive: bool, statusword: int,
                   stranger: bool = False) -> int:
    """The ``/seat/applied`` reason code of a step from the drive's statusword (bit 8 held,
    bit 14 RPDO deadline: :mod:`.cia402`) and the host's state; ``stranger``: a stranger's
    command was refused over the step (foreign_publisher, unless u = 0 is passive)."""
    if not active:
        return APPLIED_INACTIVE
    if passive or statusword & 0x6F != 0x27 or statusword & SW_DEADLINE:
        return APPLIED_PASSIVE
    if stranger:
        return APPLIED_FOREIGN
    return APPLIED_HELD if statusword & SW_HELD else APPLIED_FRESH


class CanopenDriver:
    """The driver (see the module). ``link_cfg``: the bus and drive; ``ka_n`` the force at
    u = 1 [N]; ``timeout_steps`` the command timeout in samples; ``max_steps`` the drive's
    length (0: until stopped); ``clock_every`` lockstep /clock period [samples];
    ``controller_gid`` the command publisher's GID given at bring-up (None: pinned from the
    graph, :meth:`observe_publishers`)."""

    def __init__(self, link_cfg: LinkConfig, port: DriverPort, ka_n: float, timeout_steps: int,
                 max_steps: int = 0, clock_every: int = 10, wait_for_graph_s: float = 30.0,
                 controller_gid: bytes | None = None):
        self.port = port
        self.cfg = link_cfg
        self.ka_n = float(ka_n)
        self.dt_ns = int(round(1e9 / link_cfg.rate_hz))
        self.max_steps = int(max_steps)
        self.clock_every = max(1, int(clock_every))
        self.wait_for_graph_s = float(wait_for_graph_s)
        self.rules = CommandRules(timeout_steps, window=_LAT_RING)
        self.pin = PublisherPin(controller_gid)
        self.latency = LatencyRing(_LAT_RING)
        self._pub_wall = [0] * 1024
        self.link: CanopenLink | None = None
        self.stamp0_ns = 0
        self.k = -1
        self.active = False
        self.done = False
        self.ident: dict = {}
        self.c = dict(published=0, sample_gaps=0, cmd_received=0, cmd_sent=0, cmd_inactive=0,
                      lockstep_flush_timeouts=0, start_timeouts=0, cmd_conflicts=0)
        self._starter: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Open the bus, check and configure the drive. Raises LinkError (one line)."""
        self.link = CanopenLink(self.cfg, self._on_sample, self.port.event)
        self.link.before_sync = self._before_sync
        self.link.on_bus_lost = self._bus_lost
        try:
            self.link.open()
            self.ident = self.link.configure(self.ka_n)
        except LinkError:
            self.link.close()
            self.link = None
            raise
        self.port.event("INFO", "drive {} on {} {}: vendor 0x{:08X} product 0x{:08X} revision "
                        "0x{:08X}; cyclic synchronous torque".format(
                            self.cfg.node_id, self.cfg.interface, self.cfg.channel,
                            self.ident["vendor_id"], self.ident["product_code"],
                            self.ident["revision"]))

    def activate(self) -> None:
        """NMT operational, Shutdown, Switch on; Enable operation once the graph is complete
        (in a thread: the drive's sample 0 comes at the next SYNC)."""
        self.link.activate()
        self.active = True
        self._starter = threading.Thread(target=self._start, name="canopen_start",
                                         daemon=True)
        self._starter.start()

    def _start(self) -> None:
        t0 = time.monotonic()
        while self.active and (what := self.port.graph_ready()):
            if time.monotonic() - t0 > self.wait_for_graph_s:
                self.c["start_timeouts"] += 1
                self.port.event("ERROR", f"waiting for {what} timed out")
                self.port.drive_complete()
                return
            time.sleep(0.02)
        if not self.active:
            return
        try:
            self.link.enable()
        except LinkError as exc:
            self.port.event("ERROR", str(exc))
            self.port.drive_complete()
            return
        self.port.event("INFO", f"drive {self.cfg.node_id} operation enabled; graph complete: "
                                "stepping")

    def deactivate(self) -> None:
        """Zero torque, Disable operation; every later step is recorded inactive."""
        self.active = False
        if self.link is not None:
            self.link.deactivate()

    def cleanup(self) -> None:
        """NMT stop, close the bus."""
        self.active = False
        link = self.link
        if link is not None:
            try:
                link.cleanup()
            finally:
                link.close()
                self.link = None
                if link.bus is not None:
                    self.port.event("INFO", f"bus closed: {link.bus.tx} frames sent, "
                                    f"{link.bus.rx} received; " + ", ".join(
                                        f"{n}={v}" for n, v in link.c.items()))

    # ------------------------------------------------------------------ commands
    def admit(self, gid: bytes) -> bool:
        """True if a command from publisher ``gid`` is the pinned controller's; a stranger's
        is refused by the rules (never sent, counted ``foreign_publisher``)."""
        if self.pin.admit(gid):
            return True
        self.rules.refuse_stranger()
        return False

    def observe_publishers(self, event: str) -> None:
        """The pin's event of the graph's command publishers (``watch_publishers``): a new
        stranger is an ERROR naming it; control goes on with the controller's commands."""
        if event == "stranger":
            self.c["cmd_conflicts"] += 1
            self.port.event("ERROR", self.pin.error(TOPICS.command))

    def offer(self, stamp_ns: int, u: float, received_ns: int) -> None:
        """A command u [-] answering the sample of ``stamp_ns`` (received at ``received_ns``,
        system clock [ns]): the device rules take or refuse it; a taken one goes out in
        RPDO 1 at once (zero torque while the link is passive)."""
        self.c["cmd_received"] += 1
        j = sample_of_stamp(stamp_ns, self.stamp0_ns, self.dt_ns)
        if self.k < 0 or not self.rules.offer(j, u, self.k):
            return
        self.latency.add(received_ns - self._pub_wall[j % len(self._pub_wall)])
        if not self.active or self.link is None:
            self.c["cmd_inactive"] += 1
            return
        self.link.command(j, self.rules.u)
        self.c["cmd_sent"] += 1

    # ------------------------------------------------------------------ samples
    def stamp(self, k: int) -> tuple[int, int]:
        return divmod(self.stamp0_ns + k * self.dt_ns, 1_000_000_000)

    def _on_sample(self, s: Sample) -> None:
        """The TPDOs of one SYNC (bus thread): the record of the step that led here, then
        the sample."""
        if self.done:
            return
        k = s.k
        port = self.port
        if k == 0 or self.k < 0:
            self.stamp0_ns = (time.time_ns() // self.dt_ns) * self.dt_ns - k * self.dt_ns
            self.rules.restart(k)
            if self.cfg.lockstep:
                port.publish_clock(*self.stamp(k))
        elif k > self.k + 1:
            self.c["sample_gaps"] += k - self.k - 1
        if self.k >= 0 and k > 0:
            j = k - 1
            link = self.link
            why = applied_reason(self.active, link is not None and link.passive, s.statusword,
                                 self.rules.stranger_seen())
            ref = self.rules.j
            age = j - ref if ref >= self.rules.first else -1
            port.publish_applied(j, *self.stamp(j), s.applied_u, why, age)
        self.k = k
        sec, nsec = self.stamp(k)
        self._pub_wall[k % len(self._pub_wall)] = time.time_ns()
        port.publish_sample(k, sec, nsec, s)
        self.c["published"] += 1
        end = bool(self.max_steps) and k >= self.max_steps
        if self.cfg.lockstep and (k % self.clock_every == 0 or end or k % FLUSH_STEPS == 0):
            port.publish_clock(sec, nsec)
        if end:
            self.done = True
            port.event("INFO", f"drive complete: sample {k}")
            threading.Thread(target=port.drive_complete, daemon=True).start()

    def _bus_lost(self, why: str) -> None:
        if not self.done:
            self.done = True
            threading.Thread(target=self.port.fail, args=(f"drive {self.cfg.node_id}: {why}",),
                             daemon=True).start()

    def _before_sync(self) -> None:
        """Lockstep (the link's SYNC thread): let the readers catch up now and then."""
        if self.k > 0 and self.k % FLUSH_STEPS == 0 and self.k != getattr(self, "_flushed", -1):
            self._flushed = self.k
            if self.port.flush_readers():
                self.c["lockstep_flush_timeouts"] += 1

    # ------------------------------------------------------------------ status
    def values(self) -> dict:
        """Counters of the driver, the rules, the link and the bus [SI, ms]."""
        v = dict(self.c)
        rc = self.rules.counters
        v.update(cmd_nan=rc["cmd_nan"], cmd_clamped=rc["cmd_clamped"],
                 cmd_foreign=rc["cmd_foreign"], cmd_late=rc["cmd_late"],
                 foreign_publisher=rc["foreign_publisher"])
        link = self.link
        if link is not None:
            v.update({f"link_{n}": x for n, x in link.c.items()})
            if link.bus is not None:
                v.update(bus_frames_tx=link.bus.tx, bus_frames_rx=link.bus.rx,
                         bus_tx_errors=link.bus.tx_errors)
            v.update(passive=link.passive, passive_why=link.passive_why or "none")
        v.update(self.latency.percentiles_ms())
        v["sim_time_s"] = max(self.k, 0) * self.dt_ns * 1e-9
        v["drive_duration_s"] = self.max_steps * self.dt_ns * 1e-9
        return v

    def status(self) -> tuple[str, str]:
        """``(level, text)`` of the periodic status."""
        link = self.link
        if link is None:
            return "WARN", "bus closed"
        if link.passive:
            return "ERROR", f"{link.passive_why}: commanding zero torque"
        if not self.active:
            return "WARN", "inactive: zero torque"
        if self.pin.strangers:
            return "ERROR", self.pin.error(TOPICS.command)
        if self.k < 0:
            return "WARN", "waiting for the controller and subscribers"
        return "OK", "running"
