"""Bus and drive faults (docs/hardware.md, CANopen): each is counted, makes the host passive
or is refused in one line, and the drive's torque is zero within its watchdog time, read
from the emulated drive's own record (the torque it applied per step, and its events).

Quick tier: hub, drive and link in threads of this process over real TCP sockets, with the
hub's fault injector on the wire (see tests/canopen_bench.py). Kills of whole processes are
in tests/test_canopen_kill_ros.py.
"""
from __future__ import annotations

import time

import can
import pytest

from seat_canopen.cia402 import State
from seat_canopen.faults import parse_fault
from seat_canopen.link import LinkError

from canopen_bench import Bench, said, wait_until


@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path)
    yield b
    b.close()


def _inject(bench: Bench, spec: str) -> int:
    """Add a hub fault now; returns the drive's sample at that moment."""
    k0 = bench.step_now()
    bench.hub.faults.add(parse_fault(spec, bench.hub.now_s()))
    return k0


def _zero_from(bench: Bench, k: int, settle_steps: int = 20) -> None:
    """The drive applied zero torque at every step from k on (and took some)."""
    wait_until(lambda: len(bench.drive.rec_u) > k + settle_steps, 5)
    with bench.drive.lock:
        u = list(bench.drive.rec_u)
    assert any(x != 0.0 for x in u[:k]), "no torque before the fault: nothing shown"
    assert all(x == 0.0 for x in u[k:]), [i for i, x in enumerate(u) if i >= k and x != 0.0][:5]


def test_a_drive_that_does_not_answer_sdo_is_refused_in_one_line(bench):
    bench.hub.faults.add(parse_fault("drop:1:id=0x583"))
    link = bench.host(sdo_timeout_s=0.3)
    with pytest.raises(LinkError) as exc:
        link.configure(bench.drive.params.ka)
    text = str(exc.value)
    assert "\n" not in text and "drive 3 does not answer SDO (identity 0x1018:1)" in text
    assert bench.drive.rec_u == [] and bench.drive.state == State.SWITCH_ON_DISABLED


def test_a_second_sync_producer_makes_the_host_passive(bench):
    link = bench.running_host()
    other = can.Bus(interface="slcan", channel=bench.channel, bitrate=1000000,
                    sleep_after_open=0)
    try:
        wait_until(lambda: len(bench.hub.clients) == 3)
        k0 = bench.step_now()
        other.send(can.Message(arbitration_id=0x080, is_extended_id=False, data=b""))
        wait_until(lambda: link.passive, 2)
    finally:
        other.shutdown()
    assert link.c["foreign_syncs"] == 1 and said(bench, "second SYNC producer")
    _zero_from(bench, k0 + 1 + bench.drive.wd_steps)


def test_an_rpdo_of_the_wrong_length_is_refused_by_the_drive(bench):
    link = bench.running_host()
    k0 = _inject(bench, "truncate:1:id=0x203")
    wait_until(lambda: link.passive, 2)
    d = bench.drive
    assert d.c["rpdo_bad_length"] > 0 and d.c["emcy_tx"] >= 1
    wait_until(lambda: said(bench, "EMCY 0x8210"), 2)
    assert link.c["emcy"] >= 1
    _zero_from(bench, k0 + 1 + d.wd_steps)            # the drive's own RPDO deadline


def test_a_tpdo_of_the_wrong_length_makes_the_host_passive(bench):
    link = bench.running_host()
    k0 = _inject(bench, "truncate:1:id=0x183")
    wait_until(lambda: link.passive, 2)
    assert link.c["tpdo_bad_length"] >= 1 and said(bench, "TPDO 1 of 7 bytes")
    _zero_from(bench, k0 + 1 + bench.drive.wd_steps)


def test_the_drives_heartbeat_lost_at_the_host(bench):
    link = bench.running_host(drive_timeout_ms=150)
    k0 = _inject(bench, "drop:1:id=0x703")
    wait_until(lambda: link.passive, 2)
    assert link.c["drive_heartbeat_lost"] == 1 and said(bench, "heartbeat of drive 3 lost")
    # the host's detection time (its check runs every 10 cycles) plus the RPDO's way
    limit = k0 + int(round((0.150 + 10 / bench.rate_hz) * bench.rate_hz)) + 2 + \
        bench.drive.wd_steps
    _zero_from(bench, limit)


def test_the_hosts_heartbeat_lost_at_the_drive(bench):
    link = bench.running_host(consumer_ms=150)
    t0 = time.time()
    _inject(bench, "drop:1:id=0x77F")
    wait_until(lambda: bench.drive.state == State.QUICK_STOP, 2)
    trip = next(e for e in bench.drive.events if e["kind"] == "heartbeat lost")
    assert trip["t_s"] - t0 <= 0.150 + 0.060 and trip["age_s"] > 0.150
    _zero_from(bench, trip["k"] + 1)
    wait_until(lambda: said(bench, "EMCY 0x8130"), 2)  # the drive's EMCY reached the host
    assert link.passive


def test_an_emcy_of_the_drive(tmp_path):
    b = Bench(tmp_path, fault_at_s=0.5)
    try:
        link = b.running_host()
        wait_until(lambda: b.drive.state == State.FAULT, 5)
        ev = next(e for e in b.drive.events if e["kind"] == "emcy")
        wait_until(lambda: said(b, "EMCY 0x4310"), 2)
        assert link.passive and said(b, "error register 0x09")
        _zero_from(b, ev["k"])
        # the fault stays until an explicit configure resets it
        time.sleep(0.1)
        assert b.drive.state == State.FAULT
        link.configure(b.drive.params.ka)
        assert b.drive.state == State.SWITCH_ON_DISABLED
        assert any("FAULT" in t and "fault reset" in t for _lv, t in b.events)
    finally:
        b.close()


def test_bus_off_stops_the_torque_through_the_drives_own_watchdog(bench):
    link = bench.running_host(consumer_ms=150, drive_timeout_ms=150)
    t0 = time.time()
    _inject(bench, "busoff:1:0:0.5")
    wait_until(lambda: bench.drive.state == State.QUICK_STOP, 2)
    trip = next(e for e in bench.drive.events if e["kind"] == "heartbeat lost")
    assert trip["t_s"] - t0 <= 0.150 + 0.060
    wait_until(lambda: link.passive, 2)
    assert link.c["drive_heartbeat_lost"] == 1
    wait_until(lambda: bench.hub.faults.injected["busoff_lost"] > 0)
    time.sleep(0.55)                                    # the bus is back
    _zero_from(bench, trip["k"] + 1)
