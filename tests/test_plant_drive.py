"""The simulated plant's drive without ROS (seat_sim.drive): a lockstep drive whose port
answers every state with the LQR is the offline engine's closed loop, to the bit; a port
that never answers gets the fail-passive timeout in simulated time; a late road waits."""
from __future__ import annotations

import numpy as np
import pytest

from seat_common.interfaces import APPLIED_FRESH, APPLIED_HELD, APPLIED_PASSIVE
from seat_control.closed_loop import simulate
from seat_control.controllers import make_controller
from seat_sim.discrete import discretize
from seat_sim.drive import PlantDrive, graph_missing, plant_status
from seat_sim.nodes.sim_params import SIM_PARAMS

N = 1200


def _cfg(**over):
    cfg = {s.name: s.default for s in SIM_PARAMS}
    cfg.update(over)
    return cfg


class Port:
    """A port that answers each state with ``law`` (None: never) and records what the
    plant published and applied."""

    def __init__(self, drive: PlantDrive, law=None) -> None:
        self.drive, self.law = drive, law
        self.pending: list = []
        self.states, self.applied, self.clock, self.events, self.lines = [], [], [], [], []

    def publish_sensors(self, k, a, af, tyre_dyn):
        pass

    def publish_state(self, k, x, tyre_dyn):
        self.states.append((k, x.copy()))
        if self.law is not None:
            self.pending.append((self.drive.stamp0_ns + k * self.drive.dt_ns,
                                 self.law.command(x)))

    def publish_applied(self, k, u, why, age_steps):
        self.applied.append((k, u, why))

    def report_fail_passive(self, age_steps):
        self.events.append(age_steps)

    def publish_clock(self, k):
        self.clock.append(k)

    def take_commands(self):
        while self.pending:
            stamp, u = self.pending.pop(0)
            self.drive.offer(stamp, u, 0)

    def wait_command(self, timeout_s):
        pass

    def flush_readers(self):
        return False

    def log(self, text, warn=False):
        self.lines.append(text)


def _road(n):
    z = 0.01 * np.sin(2 * np.pi * 1.5 * np.arange(n) * 1e-3)
    z[n // 2:] += 0.05                       # a 5 cm rise
    return z


def _drive(n, law=None, wait_s=0.05, road_n=None):
    d = PlantDrive.from_config(_cfg(duration_s=n * 1e-3))
    z = _road(n + 2)
    m = len(z) if road_n is None else road_n
    d.road.put(np.arange(m) * d.dt_ns, z[:m], np.ones(m, bool))
    d.actuator_on = True
    d.start()
    port = Port(d, law)
    d.run_lockstep(port, 1_000_000_000, wait_s, clock_every=50)
    return d, port, z


@pytest.mark.parametrize("name", ["lqr", "pid"])
def test_a_lockstep_drive_is_the_offline_closed_loop(name):
    law = make_controller(name)
    law.reset()
    d, port, z = _drive(N, law)
    ref = simulate(discretize(dt_s=1e-3), make_controller(name), z[:N])
    u = np.array([a[1] for a in port.applied])
    assert [a[0] for a in port.applied] == list(range(N))
    assert {a[2] for a in port.applied} == {APPLIED_FRESH}
    np.testing.assert_array_equal(u, ref.u)
    x = np.array([s[1] for s in port.states[:N]])
    np.testing.assert_array_equal(x, ref.x)
    assert port.clock[0] == 0 and port.clock[-1] == N and 50 in port.clock
    assert any(line.startswith(f"drive complete: {N} steps") for line in port.lines)


def test_no_answer_holds_then_goes_passive_in_simulated_time():
    d, port, _ = _drive(100, law=None, wait_s=0.001)
    why = [a[2] for a in port.applied]
    steps = d.rules.timeout_steps
    assert set(why[:steps]) <= {APPLIED_HELD, APPLIED_PASSIVE}
    assert set(why[steps:]) == {APPLIED_PASSIVE}
    assert all(a[1] == 0.0 for a in port.applied)
    assert d.counters["lockstep_timeouts"] >= 1


def test_a_road_that_stops_is_waited_for_then_held():
    d, port, z = _drive(60, law=make_controller("lqr"), road_n=30)
    assert d.counters["road_late"] == 60 - 30 + 1 - 1     # steps 30..59 ran on a held road
    assert d.road.at(45) == z[29]


def test_the_catch_up_integrates_every_step_and_samples_within_its_budget():
    import time
    d = PlantDrive.from_config(_cfg())
    d.road.put(np.arange(100) * d.dt_ns, _road(100), np.ones(100, bool))
    d.start()
    port = Port(d)
    k = d.catch_up(port, 0, 40, time.monotonic_ns() - 10**9)    # budget spent already
    assert k == 40 and [a[0] for a in port.applied] == list(range(40))
    assert [s[0] for s in port.states] == [40] and d.counters["samples_skipped"] == 39


def test_the_plant_says_what_it_waits_for_before_its_first_step():
    assert graph_missing(-1, 1, 2, 2, True, 2).startswith("road on")
    assert graph_missing(10, 0, 2, 2, True, 2).startswith("controller on")
    assert graph_missing(10, 1, 1, 2, True, 2).startswith("controller on")
    assert graph_missing(10, 0, 2, 2, False, 2) == ""
    assert graph_missing(10, 1, 2, 2, True, 2) == ""


def test_the_status_names_a_stranger_after_a_fail_passive():
    c = dict(cmd_nan=0, cmd_foreign=0, cmd_frame=0, road_late=0, foreign_publisher=0)
    base = dict(stranger="", actuator_on=True, lifecycle="active", stepping=True,
                fail_passive=False, stalled="", waited_s=0.0, started=True, counters=c,
                command_topic="seat/actuator_cmd")
    assert plant_status(**base) == ("OK", "running")
    err = "foreign publisher on seat/actuator_cmd (/x)"
    assert plant_status(**dict(base, stranger=err)) == ("ERROR", err)
    assert "fail-passive" in plant_status(**dict(base, stranger=err, fail_passive=True))[1]
    assert plant_status(**dict(base, counters=dict(c, foreign_publisher=2)))[0] == "WARN"
    assert plant_status(**dict(base, actuator_on=False))[0] == "WARN"
    assert plant_status(**dict(base, stalled="the road", waited_s=6.0))[0] == "WARN"
    # the start-up is no warning: an ordinary drive ends without one (its timeout is)
    assert plant_status(**dict(base, started=False)) == ("OK",
                                                         "waiting for road and controller")
    assert plant_status(**dict(base, counters=dict(c, road_late=3)))[0] == "WARN"


def test_the_timing_record_tells_a_clean_start_from_a_passive_one(tmp_path):
    """``bench --start`` reads the plant's saved record: a drive answered from state 0 has
    no non-fresh step among its first 100; one never answered has 100."""
    from seatstack.bench.runner import start_non_fresh

    def record(law, name):
        d = PlantDrive.from_config(_cfg(duration_s=0.2, timing_file="x"))
        d.road.put(np.arange(300) * d.dt_ns, _road(300), np.ones(300, bool))
        d.actuator_on = True
        d.start()
        d.run_lockstep(Port(d, law), 1_000_000_000, 0.001, clock_every=50)
        d.save_timing(tmp_path / name)
        return dict(np.load(tmp_path / name))
    assert start_non_fresh(record(make_controller("lqr"), "a.npz")) == 0
    assert start_non_fresh(record(None, "b.npz")) == 100
    assert start_non_fresh({"why": np.zeros(50, np.int8)}) is None     # too short a drive
