"""The emulated CiA 402 drive (no ROS, no process): its power state machine against
canopen's own CiA 402 tables, and the drive on the hub driven by canopen's host side.

The hub, the drive (``canopen.LocalNode``) and the host (``canopen.RemoteNode`` /
``BaseNode402`` through :class:`seat_canopen.link.CanopenLink`) run in threads of this
process and talk over real TCP sockets with unmodified python-can buses (socketcand for the
drive and the link, slcan for the raw SDO host).
"""
from __future__ import annotations

import time

import can
import canopen
import pytest
from canopen.profiles.p402 import State402

from seat_canopen.cia402 import State, next_state, statusword
from seat_canopen.drive import EDS_PATH
from seat_canopen.link import LinkError

from canopen_bench import Bench as _Bench
from canopen_bench import wait_until as _wait

_ALL = [State.NOT_READY, State.SWITCH_ON_DISABLED, State.READY, State.SWITCHED_ON,
        State.ENABLED, State.QUICK_STOP, State.FAULT_REACTION, State.FAULT]


@pytest.mark.parametrize("pair", [p for p in State402.TRANSITIONTABLE
                                  if "START" not in p and p[0] not in
                                  ("NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE")])
def test_each_transition_of_canopens_table(pair):
    """canopen's host drives the drive with these controlwords; the drive must follow."""
    src, dst = pair
    cw = State402.TRANSITIONTABLE[pair]
    assert next_state(src, cw, 0) == dst


@pytest.mark.parametrize("state", _ALL)
def test_statusword_reads_as_its_state_through_canopens_masks(state):
    sw = statusword(state)
    hits = [name for name, (mask, value) in State402.SW_MASK.items() if sw & mask == value]
    assert hits == [state]


def test_fault_is_left_only_on_a_rising_fault_reset():
    assert next_state(State.FAULT, 0x000F, 0) == State.FAULT
    assert next_state(State.FAULT, 0x0080, 0x0080) == State.FAULT     # held, not a new edge
    assert next_state(State.FAULT, 0x0080, 0x0000) == State.SWITCH_ON_DISABLED
    assert next_state(State.SWITCH_ON_DISABLED, 0x000F, 0) == State.SWITCH_ON_DISABLED, \
        "enable operation may not skip Shutdown from SWITCH ON DISABLED"


# --------------------------------------------------------------------- on the bus
@pytest.fixture
def bench(tmp_path):
    b = _Bench(tmp_path)
    yield b
    b.close()


def test_power_state_machine_over_sdo_each_step_read_back(bench):
    """Controlwords written by SDO, each state read back in the statusword (0x6041) through
    canopen's CiA 402 masks; CST is the only mode; enable needs the mode set."""
    net = canopen.Network(can.Bus(interface="slcan", channel=bench.channel,
                                  bitrate=1000000, sleep_after_open=0))
    net.connect()
    _wait(lambda: len(bench.hub.clients) == 2)
    try:
        node = net.add_node(3, EDS_PATH)
        node.sdo.RESPONSE_TIMEOUT = 2.0

        def state() -> str:
            sw = node.sdo[0x6041].raw
            return next(n for n, (m, v) in State402.SW_MASK.items() if sw & m == v)

        assert state() == "SWITCH ON DISABLED"
        with pytest.raises(canopen.SdoAbortedError) as exc:
            node.sdo[0x6060].raw = 4                       # profile torque: not supported
        assert exc.value.code == 0x06090030
        for cw, want in ((0x06, "READY TO SWITCH ON"), (0x07, "SWITCHED ON"),
                         (0x0F, "SWITCHED ON")):           # no mode of operation yet
            node.sdo[0x6040].raw = cw
            assert state() == want
        node.sdo[0x6060].raw = 10
        assert node.sdo[0x6061].raw == 10
        node.sdo[0x6040].raw = 0x0F
        assert state() == "OPERATION ENABLED"
        assert node.sdo[0x6041].raw & 0x1000, "bit 12: the target torque is followed (CST)"
        node.sdo[0x6040].raw = 0x02
        assert state() == "QUICK STOP ACTIVE"
        node.sdo[0x6040].raw = 0x00
        assert state() == "SWITCH ON DISABLED"
    finally:
        net.disconnect()
    assert bench.drive.c["mode_refused"] == 1


def test_the_host_brings_it_up_and_a_command_is_applied_at_the_next_sync(bench):
    link = bench.host()
    ident = link.configure(bench.drive.params.ka)
    assert ident["vendor_id"] == canopen.import_od(EDS_PATH)[0x1018][1].default
    link.activate()
    assert bench.drive.state == State.SWITCHED_ON
    link.enable()
    _wait(lambda: bench.samples, 5)
    assert bench.drive.state == State.ENABLED
    u_cmd = 0.25
    for _ in range(100):                       # answer each sample as it comes
        n = len(bench.samples)
        link.command(bench.samples[-1].k, u_cmd)
        _wait(lambda: len(bench.samples) > n, 2)
    link.deactivate()
    assert bench.drive.state == State.SWITCHED_ON
    link.cleanup()
    d = bench.drive
    fresh = [u for u, why in zip(d.rec_u, d.rec_why) if why == 0]
    assert len(fresh) >= 50
    q = d.rated_n * 1e-3 / d.params.ka                 # one per mille of 0x6076, as u
    assert all(abs(u - u_cmd) <= q / 2 + 1e-12 for u in fresh)
    s = [x for x in bench.samples if x.applied_u != 0.0]
    assert s and abs(s[-1].applied_u - u_cmd) <= q, "0x6074 carries the applied torque"
    assert all(x.state is not None and len(x.state) == 7 for x in bench.samples)
    assert d.c["rpdo_bad_length"] == 0 and d.c["emcy_tx"] == 0


def test_heartbeat_loss_of_the_host_quick_stops_the_drive_within_its_consumer_time(bench):
    link = bench.host(consumer_ms=150, heartbeat_ms=10)
    link.configure(bench.drive.params.ka)
    link.activate()
    link.enable()
    _wait(lambda: bench.samples, 5)
    _wait(lambda: bench.drive.c["heartbeat_rx"] > 5, 5)
    link._hb_task.stop()                              # the host's heartbeat stops
    t_stop = time.time()
    _wait(lambda: bench.drive.state == State.QUICK_STOP, 2)
    trip = next(e for e in bench.drive.events if e["kind"] == "heartbeat lost")
    assert trip["t_s"] - t_stop <= 0.150 + 0.060      # consumer time + its 1 ms poll, loaded
    assert trip["age_s"] > 0.150
    k_trip = trip["k"]
    time.sleep(0.1)
    d = bench.drive
    assert all(u == 0.0 for u in d.rec_u[k_trip + 1:]), "torque after the trip"
    assert d.c["heartbeat_trips"] == 1 and d.c["emcy_tx"] == 1
    _wait(lambda: any("EMCY 0x8130" in t for _lv, t in bench.events), 2)   # the host saw it
    assert link.passive


def test_a_drive_without_cst_is_refused_at_configure(tmp_path):
    text = open(EDS_PATH, encoding="ascii").read()
    eds = tmp_path / "no_cst.eds"
    i = text.index("[6502]")
    j = text.index("DefaultValue=", i)
    k = text.index("\n", j)
    eds.write_text(text[:j] + "DefaultValue=0x00000000" + text[k:], encoding="ascii")
    b = _Bench(tmp_path, eds=str(eds))
    try:
        link = b.host()
        with pytest.raises(LinkError, match="no cyclic synchronous torque in 0x6502"):
            link.configure(b.drive.params.ka)
    finally:
        b.close()


def test_an_identity_mismatch_is_refused_at_configure(bench):
    link = bench.host(product_code=0x1234)
    with pytest.raises(LinkError, match="identity mismatch, 0x1018 product_code"):
        link.configure(bench.drive.params.ka)
    assert bench.drive.state == State.SWITCH_ON_DISABLED
