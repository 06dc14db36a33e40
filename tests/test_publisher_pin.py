"""The command pin without ROS (seat_common.publisher_pin), its reason code in the device
rules, and the plant's command reader (seat_common.cdr.read_vector3_stamped) against
rclpy's serialiser."""
from __future__ import annotations

import math

import pytest

from seat_common.cdr import CdrError, read_vector3_stamped
from seat_common.interfaces import (APPLIED_FOREIGN, APPLIED_FRESH, APPLIED_HELD,
                                    APPLIED_PASSIVE, APPLIED_REASONS)
from seat_common.publisher_pin import GID_BYTES, PublisherPin, parse_gid
from seat_sim.device import CommandRules

A, B, C = (bytes([i]) * GID_BYTES for i in (1, 2, 3))


def test_the_only_publisher_at_bring_up_is_pinned_and_strangers_are_named():
    p = PublisherPin()
    assert not p.admit(A)                              # nothing admitted before the pin
    assert p.observe([]) == "" and p.gid is None
    assert p.observe([(A, "/ctl"), (B, "/x")]) == "stranger" and p.gid is None
    assert p.observe([(A, "/ctl")]) == "pinned" and p.gid == A and p.node == "/ctl"
    assert p.admit(A) and not p.admit(B)
    assert p.observe([(A, "/ctl"), (B, "/x")]) == "stranger"
    assert p.names() == "/x" and "(/x)" in p.error("seat/actuator_cmd")
    assert p.observe([(B, "/x"), (A, "/ctl")]) == "" and p.appeared == 2
    assert p.observe([(A, "/ctl")]) == "gone" and p.error("t") == ""
    # the controller left: a restarted one (a new GID), alone on the topic, is pinned
    assert p.observe([]) == ""
    assert p.observe([(C, "/ctl")]) == "repinned" and p.admit(C) and not p.admit(A)
    assert p.repins == 1
    # ... but not while a stranger is there too
    q = PublisherPin()
    q.observe([(A, "/ctl")])
    assert q.observe([(B, "/x"), (C, "/ctl")]) == "stranger" and q.gid == A


def test_a_given_gid_is_never_replaced():
    p = PublisherPin(A)
    assert p.admit(A) and p.fixed
    assert p.observe([(B, "/x")]) == "stranger" and p.gid == A and not p.admit(B)


@pytest.mark.parametrize("text,ok", [("", None), ("01" * 16, b"\x01" * 16),
                                     ("01.0f." + "00" * 14, bytes([1, 15]) + bytes(14))])
def test_gid_parameter(text, ok):
    assert parse_gid(text) == ok


@pytest.mark.parametrize("bad", ["01" * 15, "zz" * 16, "01" * 17])
def test_a_bad_gid_parameter_is_one_line_naming_it(bad):
    with pytest.raises(ValueError, match="command_publisher_gid must be 32 hex digits"):
        parse_gid(bad)


def test_a_refused_strangers_command_marks_the_step_but_never_changes_u():
    r = CommandRules(timeout_steps=3)
    assert APPLIED_REASONS[APPLIED_FOREIGN] == "foreign_publisher"
    assert r.offer(0, 0.4, 0)
    r.refuse_stranger()
    assert r.select(0) == (0.4, APPLIED_FOREIGN, 0)         # the controller's u, fresh
    assert r.select(1) == (0.4, APPLIED_HELD, 1)             # once per refusal
    r.refuse_stranger()
    assert r.select(2) == (0.4, APPLIED_FOREIGN, 2)          # held, and marked
    r.refuse_stranger()
    assert r.select(3) == (0.0, APPLIED_PASSIVE, 3)          # the timeout is shown first
    assert r.counters["foreign_publisher"] == 3
    assert r.offer(4, -0.2, 4) and r.select(4) == (-0.2, APPLIED_FRESH, 0)


@pytest.mark.parametrize("frame", ["seat_link", "", "x" * 7, "ü"])
def test_the_command_reader_agrees_with_rclpy(frame):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message
    m = Vector3Stamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = -3, 999_999_999
    m.vector.x, m.vector.y, m.vector.z = -1.0, math.pi, 0.99
    data = serialize_message(m)
    assert read_vector3_stamped(data) == (-3, 999_999_999, frame, -1.0, math.pi, 0.99)
    for cut in (4, len(data) - 1):
        with pytest.raises(CdrError):
            read_vector3_stamped(data[:cut])
    with pytest.raises(CdrError):
        read_vector3_stamped(b"\x00\x07" + data[2:])
