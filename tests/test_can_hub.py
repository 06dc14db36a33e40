"""The CAN hub, the stand-in for the wire (no ROS, no process: the hub serves in a thread).

Its clients are unmodified python-can ``slcan`` buses on ``socket://127.0.0.1:PORT`` URLs,
as the driver and the emulated drive use it; the bus log is read back with python-can's own
reader; the fault injector is driven through the real control port.
"""
from __future__ import annotations

import json
import socket
import threading
import time

import can
import pytest

from seat_canopen.faults import parse_fault
from seat_canopen.hub import Hub, format_slcan, parse_slcan


class _HubThread:
    def __init__(self, **kw) -> None:
        self.hub = Hub(**kw)
        self.thread = threading.Thread(target=self.hub.run, daemon=True)
        self.thread.start()
        self.buses: list[can.BusABC] = []

    def client(self) -> can.BusABC:
        bus = can.Bus(interface="slcan", channel=f"socket://127.0.0.1:{self.hub.address[1]}",
                      bitrate=1000000, sleep_after_open=0)
        self.buses.append(bus)
        _wait(lambda: len(self.hub.clients) == len(self.buses))
        return bus

    def control(self, req: dict) -> dict:
        with socket.create_connection(self.hub.control_address, timeout=5) as s:
            s.sendall((json.dumps(req) + "\n").encode())
            buf = b""
            while not buf.endswith(b"\n"):
                buf += s.recv(65536)
        return json.loads(buf)

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()
        _wait(lambda: not self.hub.clients)
        self.hub.running = False
        self.thread.join(5)
        self.hub.close()


def _wait(cond, timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.002)


def _recv_all(bus: can.BusABC, n: int, timeout_s: float = 5.0) -> list[can.Message]:
    out: list[can.Message] = []
    end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        m = bus.recv(0.05)
        if m is not None:
            out.append(m)
    return out


def _frames(n: int, can_id: int = 0x181) -> list[can.Message]:
    return [can.Message(arbitration_id=can_id + (i % 3), is_extended_id=False,
                        data=bytes([i & 0xFF, (i >> 8) & 0xFF, 0xA5][: 1 + i % 3]))
            for i in range(n)]


@pytest.fixture
def hub(tmp_path):
    h = _HubThread(log_path=str(tmp_path / "bus.asc"))
    yield h
    h.close()


def test_every_frame_reaches_every_other_client_in_order_and_not_its_sender(hub, tmp_path):
    a, b, c = hub.client(), hub.client(), hub.client()
    sent = _frames(300)
    for m in sent:
        a.send(m)
    for rx in (b, c):
        got = _recv_all(rx, len(sent))
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
            [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert a.recv(0.2) is None, "the sender got its own frame back"
    b.send(can.Message(arbitration_id=0x080, is_extended_id=False, data=b""))
    assert _recv_all(a, 1)[0].arbitration_id == 0x080
    assert _recv_all(c, 1)[0].arbitration_id == 0x080
    st = hub.control({"stats": True})
    assert st["frames_rx"] == st["frames_bus"] == st["frames_logged"] == 301
    assert st["malformed"] == 0 and len(st["clients_now"]) == 3


def test_the_bus_log_opens_with_python_cans_reader_and_holds_every_frame(tmp_path):
    h = _HubThread(log_path=str(tmp_path / "bus.asc"))
    try:
        a, b = h.client(), h.client()
        sent = _frames(120) + [can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True,
                                           data=b"\x01\x02")]
        for m in sent:
            a.send(m)
        _recv_all(b, len(sent))
    finally:
        h.close()
    logged = [m for m in can.LogReader(str(tmp_path / "bus.asc")) if not m.is_error_frame]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in logged] == \
        [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent]
    ts = [m.timestamp for m in logged]
    assert ts == sorted(ts)


def test_drop_truncate_duplicate_and_busoff_from_the_control_port(hub):
    a, b = hub.client(), hub.client()
    st = hub.control({"add": "drop:1:id=0x181"})
    assert st["faults"] == ["drop:1:id=0x181"]
    for m in _frames(9):                         # ids 0x181, 0x182, 0x183 in turn
        a.send(m)
    got = _recv_all(b, 6)
    assert sorted({m.arbitration_id for m in got}) == [0x182, 0x183] and len(got) == 6
    assert hub.control({"clear": True})["injected"]["drop"] == 3

    hub.control({"add": "truncate:1:id=0x182"})
    a.send(can.Message(arbitration_id=0x182, is_extended_id=False, data=b"\x01\x02\x03\x04"))
    assert bytes(_recv_all(b, 1)[0].data) == b"\x01\x02\x03", "a PDO of the wrong length"
    hub.control({"clear": True, "add": "duplicate:1"})
    a.send(can.Message(arbitration_id=0x183, is_extended_id=False, data=b"\x07"))
    assert len(_recv_all(b, 2)) == 2 and b.recv(0.1) is None
    hub.control({"clear": True, "add": "busoff:1:0:0.3"})       # 0.3 s from now
    a.send(can.Message(arbitration_id=0x184, is_extended_id=False, data=b"\x08"))
    assert b.recv(0.15) is None, "a frame crossed a bus that is off"
    time.sleep(0.3)
    a.send(can.Message(arbitration_id=0x185, is_extended_id=False, data=b"\x09"))
    assert _recv_all(b, 1)[0].arbitration_id == 0x185
    st = hub.control({"stats": True})
    assert st["injected"]["busoff_lost"] == 1 and st["injected"]["duplicate"] == 1


def test_a_babbling_node_floods_the_bus(hub):
    b = hub.client()
    hub.control({"add": "babble:1:0:0.2:id=0x000,hz=1000,data=0102"})
    got = _recv_all(b, 400, timeout_s=0.6)
    assert 100 <= len(got) <= 260, len(got)           # ~1 kHz for 0.2 s
    assert {(m.arbitration_id, bytes(m.data)) for m in got} == {(0x000, b"\x01\x02")}


def test_a_bad_control_line_is_answered_with_an_error_and_the_hub_serves_on(hub):
    a, b = hub.client(), hub.client()
    assert "error" in hub.control({"add": "melt:1"})
    a.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x01"))
    assert _recv_all(b, 1)[0].arbitration_id == 0x181


def test_slcan_lines_round_trip_and_malformed_lines_are_refused():
    for m in _frames(6) + [can.Message(arbitration_id=0x12345678, is_extended_id=True,
                                       data=b"\xff" * 8),
                           can.Message(arbitration_id=0x701, is_extended_id=False,
                                       is_remote_frame=True, dlc=1)]:
        back = parse_slcan(format_slcan(m)[:-1])
        assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame, back.dlc,
                bytes(back.data)) == (m.arbitration_id, m.is_extended_id, m.is_remote_frame,
                                      m.dlc, bytes(m.data))
    for bad in (b"t18130102", b"t1819" + b"00" * 9, b"tXYZ0", b"O", b"V"):
        assert parse_slcan(bad) is None


@pytest.mark.parametrize("text", ["melt", "drop:2", "drop:x", "delay:1:ms=-1",
                                  "babble:1:data=" + "00" * 9, "drop:1:2:3:4", "drop:1:foo=1"])
def test_bad_fault_specs_name_themselves(text):
    with pytest.raises(ValueError, match="fault"):
        parse_fault(text)
