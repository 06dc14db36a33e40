"""The live status model (seatstack.live.status): figures from /diagnostics statuses."""
from __future__ import annotations

import pytest

from seatstack.live.status import GraphStatus, plain_line, render


def _st(node, level=0, message="running", **values):
    return {"name": f"seatstack: {node}", "level": level, "message": message,
            "hardware_id": node, "values": {k: str(v) for k, v in values.items()}}


def _graph(ns=""):
    g = GraphStatus(total_s=20.0, speed_kmh=72.0, namespace=ns)
    g.update(_st(f"{ns}/seat_sim", published=1000, steps=1000, missed_steps=2, sim_time_s=1.0,
                 lifecycle="active", samples_skipped=0), 100.0)
    g.update(_st(f"{ns}/lqr_controller", commands=990), 100.2)
    g.update(_st(f"{ns}/seat_sim", published=1998, steps=1998, missed_steps=6,
                 sim_time_s=1.998, lifecycle="active", samples_skipped=3), 101.0)
    g.update(_st(f"{ns}/lqr_controller", commands=1990), 101.45)
    g.update(_st(f"{ns}/comfort_monitor", message="a_w", aw_rms=0.512,
                 comfort="a little uncomfortable"), 101.1)
    return g


def test_rates_are_counter_differences_over_the_publishers_stamps():
    s = _graph().snapshot()
    assert s["state_rate_hz"] == pytest.approx(998.0)            # 998 samples in 1.0 s
    assert s["command_rate_hz"] == pytest.approx(1000 / 1.25)    # 1000 commands in 1.25 s
    assert s["held_fraction"] == pytest.approx(6 / 1998)
    assert s["samples_skipped"] == 3
    assert s["drive_s"] == pytest.approx(1.998)
    assert s["distance_m"] == pytest.approx(1.998 * 20.0)        # 72 km/h = 20 m/s
    assert s["total_m"] == pytest.approx(400.0)
    assert (s["aw_rms"], s["comfort"]) == (0.512, "a little uncomfortable")
    assert s["plant_state"] == "active" and s["last_problem"] is None


def test_a_rate_needs_two_statuses_and_a_later_stamp():
    g = GraphStatus()
    g.update(_st("/seat_sim", published=10), 5.0)
    assert g.snapshot()["state_rate_hz"] is None
    g.update(_st("/seat_sim", published=20), 5.0)                # same stamp: no rate
    assert g.snapshot()["state_rate_hz"] is None


@pytest.mark.parametrize("level,message,lifecycle,state", [
    (2, "stale command: no fresh seat/actuator_cmd; applying u = 0 (fail-passive)", "active",
     "fail-passive"),
    (1, "lifecycle inactive: command path off, applying u = 0", "inactive", "inactive"),
    (1, "waiting for road and controller", "active", "waiting"),
    (2, "hardware watchdog tripped: actuator passive (u = 0)", "active", "fail-passive"),
    (0, "running", "active", "active"),
])
def test_the_plant_state_follows_its_status(level, message, lifecycle, state):
    g = GraphStatus()
    g.update(_st("/seat_sim", level, message, lifecycle=lifecycle), 1.0)
    s = g.snapshot()
    assert s["plant_state"] == state
    if level:
        assert s["last_problem"]["message"] == message
        assert s["last_problem"]["level"] == ("WARN", "ERROR")[level - 1]


def test_other_namespaces_are_ignored():
    g = _graph("/bench1")
    g.update(_st("/bench2/seat_sim", 2, "stale command (fail-passive)", published=1), 102.0)
    g.update(_st("/seat_sim", 2, "stale command (fail-passive)", published=1), 102.0)
    assert all(node.startswith("/bench1/") for node in g.nodes)
    assert g.snapshot()["plant_state"] == "active"
    assert g.snapshot()["last_problem"] is None


def test_the_views_show_every_figure():
    g = _graph()
    g.update(_st("/recorder", 1, "3 messages dropped"), 101.5)
    s = g.snapshot()
    line = plain_line(s)
    for part in ("drive 2.0/20.0 s (40 m)", "state 998.0 Hz", "command 800.0 Hz",
                 "held 0.30 %", "skipped 3", "a_w 0.512 m/s^2 (a little uncomfortable)",
                 "plant active", "last WARN recorder", "3 messages dropped"):
        assert part in line, line
    from rich.console import Console
    con = Console(width=120, record=True, file=open("/dev/null", "w"))
    con.print(render(s, per_node=True))
    text = con.export_text()
    for part in ("998.0 Hz", "800.0 Hz", "0.512 m/s²", "/comfort_monitor", "/recorder"):
        assert part in text, text


def test_a_restarted_node_gives_no_rate_until_it_has_two_statuses():
    g = GraphStatus()
    g.update(_st("/lqr_controller", commands=30000), 10.0)
    g.update(_st("/lqr_controller", commands=31000), 11.0)
    assert g.snapshot()["command_rate_hz"] == pytest.approx(1000.0)
    g.update(_st("/lqr_controller", commands=500), 12.0)        # killed and restarted
    assert g.snapshot()["command_rate_hz"] is None              # not -30500 Hz
    g.update(_st("/lqr_controller", commands=1500), 13.0)
    assert g.snapshot()["command_rate_hz"] == pytest.approx(1000.0)


def test_the_drivers_held_fraction_is_the_devices_held_over_its_commands():
    g = GraphStatus()
    g.update(_st("/seat_driver", hw_cmd_fresh=1990, hw_cmd_held=10, sim_time_s=2.0,
                 lifecycle="active"), 1.0)
    s = g.snapshot()
    assert s["plant"] == "seat_driver"
    assert s["held_fraction"] == pytest.approx(10 / 2000)


def test_a_fault_report_keeps_the_figures_it_does_not_carry():
    g = GraphStatus()
    g.update(_st("/seat_sim", published=100, steps=100, missed_steps=0, sim_time_s=0.1,
                 lifecycle="active"), 1.0)
    g.update(_st("/seat_sim", 2, "stale command: ... applying u = 0 (fail-passive)",
                 command_age_ms=10.0, steps=150, missed_steps=10), 1.05)
    s = g.snapshot()
    assert s["drive_s"] == pytest.approx(0.1) and s["plant_state"] == "fail-passive"
    assert s["held_fraction"] == pytest.approx(10 / 150)


def _lockstep_graph(now: float, message: str = "running", **plant_last):
    """A lockstep graph: the plant's statuses on the wall clock (stamps 100, 101; received
    at ``now`` - 1, ``now``), the controller's on the simulated one (stamps 50, 51), the last
    heard 20 s before ``now``, when the plant was still stepping."""
    g = GraphStatus(total_s=14.0)
    g.update(_st("/lqr_controller", commands=3000), 50.0, now_s=now - 21.0)
    g.update(_st("/lqr_controller", commands=4000), 51.0, now_s=now - 20.0)
    g.update(_st("/seat_sim", published=4500, cmd_received=4500, sim_time_s=4.5,
                 lockstep=True, lockstep_waiting_for="", lockstep_waiting_s=0.0,
                 lifecycle="active"), 100.0, now_s=now - 1.0)
    last = dict(published=4500, cmd_received=4500, sim_time_s=4.5, lockstep=True,
                lockstep_waiting_for="", lockstep_waiting_s=0.0, lifecycle="active")
    last.update(plant_last)
    g.update(_st("/seat_sim", message=message, **last), 101.0, now_s=now)
    return g


def test_a_stalled_lockstep_plant_shows_no_rate_and_what_it_waits_for():
    """The controller's last statuses (on the simulated clock, which stands still) said
    1000 commands per second; nothing is answered while the plant waits for the road."""
    import time
    g = _lockstep_graph(time.monotonic(), lockstep_waiting_for="the road on road/profile",
                        lockstep_waiting_s=12.0,
                        message="lockstep: stalled 12 s, waiting for the road on road/profile")
    s = g.snapshot()
    assert s["lockstep"] and s["waiting_for"] == "the road on road/profile"
    assert s["state_rate_hz"] == 0.0 and s["command_rate_hz"] == 0.0
    assert s["real_time_factor"] == 0.0
    assert s["nodes"]["/lqr_controller"]["rates_hz"]["commands"] == 0.0
    line = plain_line(s)
    for part in ("state 0.0 Hz", "command 0.0 Hz", "lockstep 0.00x real time",
                 "plant stalled 12 s, waiting for the road on road/profile"):
        assert part in line, line
    assert "1000" not in line


def test_lockstep_rates_are_per_second_of_the_wall_clock():
    """Stepping at twice real time: the plant's counts over its wall-clock stamps; the
    controller's statuses, one per simulated second, came 0.5 s apart."""
    import time
    now = time.monotonic()
    g = GraphStatus()
    g.update(_st("/seat_sim", published=1000, cmd_received=1000, sim_time_s=1.0,
                 lockstep=True, lockstep_waiting_for=""), 100.0, now_s=now - 1.0)
    g.update(_st("/seat_sim", published=3000, cmd_received=2990, sim_time_s=3.0,
                 lockstep=True, lockstep_waiting_for=""), 101.0, now_s=now)
    g.update(_st("/lqr_controller", commands=1000), 50.0, now_s=now - 0.5)
    g.update(_st("/lqr_controller", commands=2000), 51.0, now_s=now)
    s = g.snapshot()
    assert s["state_rate_hz"] == pytest.approx(2000.0)
    assert s["command_rate_hz"] == pytest.approx(1990.0)
    assert s["real_time_factor"] == pytest.approx(2.0)
    assert s["nodes"]["/lqr_controller"]["rates_hz"]["commands"] == pytest.approx(2000.0)
    assert s["plant_state"] == "active" and s["waiting_for"] is None
    assert "lockstep 2.00x real time" in plain_line(s)


def test_a_silent_node_shows_rate_0_not_its_last_one():
    """A controller last heard 10 s ago (dead, or on a clock that stopped) answers nothing
    now, whatever its last two statuses said; in real time too."""
    import time
    now = time.monotonic()
    g = GraphStatus()
    g.update(_st("/lqr_controller", commands=30000), 10.0, now_s=now - 11.0)
    g.update(_st("/lqr_controller", commands=31000), 11.0, now_s=now - 10.0)
    assert g.snapshot()["command_rate_hz"] == 0.0
    g.update(_st("/lqr_controller", commands=32000), 12.0)     # heard again
    assert g.snapshot()["command_rate_hz"] == pytest.approx(1000.0)


def test_a_status_right_after_another_does_not_make_a_rate_of_milliseconds():
    """A node's extra report 2 ms after its periodic one (the end of a drive) replaces it:
    the rate stays the counts over the last interval of at least 0.5 s, not 700 counts over
    2 ms (350 kHz)."""
    g = _graph()
    g.update(_st("/lqr_controller", commands=2690), 101.452)
    snap = g.snapshot()
    assert snap["command_rate_hz"] == pytest.approx((2690 - 990) / (101.452 - 100.2))
    g.update(_st("/lqr_controller", commands=3690), 102.452)          # the next interval
    assert g.snapshot()["command_rate_hz"] == pytest.approx(1000.0)
