"""The controller's core without ROS (seat_control.runtime, seat_control.drive_end): the
law the node answers with is the offline engine's, state by state; a redesign swaps whole;
states not answered still reach a law with memory; a silent plant is judged by its word."""
from __future__ import annotations

import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from seat_common.cdr import JointStateView
from seat_control.closed_loop import simulate
from seat_control.controllers import make_controller
from seat_control.drive_end import (END_OF_DRIVE_WAIT_S, PlantWatch, StaleVerdict,
                                    controller_status, drive_end_text)
from seat_control.nodes.controller_params import CONTROLLER_PARAMS
from seat_control.runtime import LawRuntime, Redesigner, check_design
from seat_sim.discrete import discretize

DT = 1e-3


def _cfg(**over) -> dict:
    cfg = {s.name: s.default for s in CONTROLLER_PARAMS}
    cfg.update(over)
    return cfg


def _road(n: int) -> np.ndarray:
    """A rough road with a 5 cm rise at 0.5 s [m]."""
    rng = np.random.default_rng(4)
    z = np.cumsum(rng.normal(scale=2e-4, size=n))
    z[n // 2:] += 0.05
    return z


def _view(k: int, x: np.ndarray, frame="seat_base") -> JointStateView:
    return JointStateView(0, k * 1_000_000, frame, (x[0], x[2], x[4]), (x[1], x[3], x[5]),
                          (x[6], 0.0, 0.0))


@pytest.mark.parametrize("name", ["lqr", "lqr-paper", "skyhook", "pid"])
def test_the_runtime_answers_as_the_offline_engine_state_by_state(name):
    """Each state of an offline closed loop (seat_control.closed_loop, a compiled loop of its
    own) answered by the runtime gives the engine's command, to the bit."""
    model = discretize(dt_s=DT)
    traj = simulate(model, make_controller(name), _road(1500))
    rt = LawRuntime(_cfg(controller=name, frame_id="seat_base"), _counters())
    got = np.array([rt.answer_state(_view(k, x))[0] for k, x in enumerate(traj.x)])
    np.testing.assert_array_equal(got, traj.u)
    assert rt.counters["commands"] == len(traj.u)
    assert rt.u_max_abs == np.max(np.abs(traj.u))


def _counters() -> dict:
    return dict(states=0, commands=0, state_nonfinite=0, state_malformed=0, state_frame=0,
                saturated=0, states_skipped=0, imu_unmatched=0, states_inactive=0)


def test_a_non_finite_or_foreign_state_is_not_answered_with_force():
    rt = LawRuntime(_cfg(frame_id="seat_base"), _counters())
    x = np.zeros(7)
    x[2] = math.nan
    assert rt.answer_state(_view(0, x)) == (0.0, False)
    assert rt.counters["state_nonfinite"] == 1
    assert rt.answer_state(_view(1, np.zeros(7), frame="other_seat")) is None
    assert rt.counters["state_frame"] == 1
    bad = JointStateView(0, 0, "seat_base", (0.0,), (0.0,), (0.0,))
    assert rt.answer_state(bad) is None and rt.counters["state_malformed"] == 1


def test_states_not_answered_still_reach_a_law_with_memory():
    """The loop answers only the newest of the states pending; a PID integrates all of them,
    so after a batch it answers as a PID that was asked at every state."""
    from seat_common.messages import state_template
    model = discretize(dt_s=DT)
    traj = simulate(model, make_controller("pid"), _road(400))
    tpl = state_template("seat_base")
    frames = [tpl.encode(0, k * 1_000_000, x[0], x[2], x[4], x[1], x[3], x[5], x[6], 0.0, 0.0)
              for k, x in enumerate(traj.x)]
    rt = LawRuntime(_cfg(controller="pid", frame_id="seat_base"), _counters())
    answered = {}
    for start in range(0, len(frames), 3):          # states come three at a time
        batch = [(f, None) for f in frames[start:start + 3]]
        s = rt.newest(lambda: batch.pop(0) if batch else None, active=True)
        k = s.nanosec // 1_000_000
        answered[k] = rt.answer_state(s)[0]
    for k, u in answered.items():
        assert u == traj.u[k]
    assert rt.counters["states_skipped"] == len(frames) - len(answered)


def test_an_inactive_runtime_takes_the_states_and_answers_none():
    rt = LawRuntime(_cfg(), _counters())
    batch = [(b"x", None)] * 4
    assert rt.newest(lambda: batch.pop() if batch else None, active=False) is None
    assert rt.counters["states_inactive"] == 4 and rt.counters["commands"] == 0


def test_a_redesign_swaps_the_whole_law_and_keeps_the_road_level():
    rt = LawRuntime(_cfg(frame_id="seat_base"), _counters())
    x = np.array([0.06, 0.0, 0.05, 0.0, 0.05, 0.0, 0.0])     # on a 5 cm rise
    for k in range(3000):
        rt.answer_state(_view(k, x))
    level = rt.running[0].level_s.copy()
    cfg = _cfg(frame_id="seat_base", delta=3.0)
    rt.install(cfg, make_controller("lqr", weights=_weights(3.0)))
    law, _stepwise, K = rt.running
    np.testing.assert_array_equal(K, make_controller("lqr", weights=_weights(3.0)).K)
    np.testing.assert_array_equal(law.level_s, level)


def _weights(delta):
    from seat_control.lqr import PAPER_WEIGHTS, BrysonWeights
    return BrysonWeights(PAPER_WEIGHTS.y_max, PAPER_WEIGHTS.alpha, delta)


def test_a_bad_design_input_is_refused_by_name():
    with pytest.raises(ValueError, match="K must have 7 values"):
        check_design(_cfg(K=[1.0, 2.0]))
    with pytest.raises(ValueError, match="delta"):
        check_design(_cfg(delta=-1.0))
    with pytest.raises(ValueError):
        LawRuntime(_cfg(controller="nonsense"), _counters())


def test_the_stroke_guard_changes_only_what_is_given():
    rt = LawRuntime(_cfg(), _counters())
    rt.update_guard({"stroke_taper": 0.5, "delta": 2.0})
    assert (rt.stroke_limit_m, rt.stroke_taper) == (0.05, 0.5)
    rt.update_guard({"stroke_limit_m": 0.03})
    assert (rt.stroke_limit_m, rt.stroke_taper) == (0.03, 0.5)


def test_a_burst_of_redesigns_ends_with_the_last():
    done, lock = [], threading.Lock()

    def apply(cfg):
        time.sleep(0.01)                          # a solve takes a while
        with lock:
            done.append(cfg["n"])
    r = Redesigner(apply)
    for n in range(20):
        r.post({"n": n})
    t = time.monotonic() + 30
    while (not done or done[-1] != 19) and time.monotonic() < t:
        time.sleep(0.01)
    r.stop()
    assert done[-1] == 19 and len(done) < 20       # the newest, not every one in turn
    assert done == sorted(done)


# ------------------------------------------------------------------ a silent plant
def test_the_plant_says_its_drive_ended():
    assert drive_end_text("/seat_sim", {"sim_time_s": "12.0", "drive_duration_s": "12"}) \
        .startswith("drive ended: seat_sim finished its 12 s drive")
    assert drive_end_text("/seat_sim", {"sim_time_s": "3.0", "drive_duration_s": "12"}) is None
    assert drive_end_text("/seat_sim", {"sim_time_s": "3.0", "drive_duration_s": "0"}) is None
    assert drive_end_text("/seat_driver", {"sim_time_s": "9", "hw_flags": "EMULATED|"
                                           "DRIVE_COMPLETE"}) is not None
    assert drive_end_text("/seat_driver", {"hw_flags": "EMULATED"}) is None


def test_a_stale_state_is_an_error_unless_the_plant_said_it_ended():
    v = StaleVerdict()
    v.open(100.0, 0.012, {"states": 5})
    assert v.decide(100.5, None, still_stale=True) is None           # still waiting
    assert v.decide(100.0 + END_OF_DRIVE_WAIT_S, None, still_stale=True)[0] == "ERROR"
    v.open(200.0, 0.012, {})
    assert v.decide(200.1, "drive ended: x", still_stale=True)[:2] == ("OK", "drive ended: x")
    v.open(300.0, 0.012, {})
    level, text, _ = v.decide(300.1, None, still_stale=False)         # states came again
    assert level == "ERROR" and "12 ms" in text
    v.open(400.0, 0.012, {})
    assert v.decide(400.0, None, still_stale=True, final=True)[0] == "ERROR"
    assert v.decide(400.0, None, still_stale=True) is None            # decided once


def _status(hid, **values):
    kv = [SimpleNamespace(key=k, value=str(v)) for k, v in values.items()]
    return SimpleNamespace(status=[SimpleNamespace(hardware_id=hid, values=kv)])


def test_the_watch_reads_only_its_own_plant():
    msgs = [_status("/other/seat_sim", sim_time_s=5, drive_duration_s=5),
            _status("/seat_sim", sim_time_s=5, drive_duration_s=5)]
    said = []
    w = PlantWatch({"/seat_sim"}, lambda: (msgs.pop(0), None) if msgs else None, said.append)
    w.open(0.0, 0.02, {})
    assert w.verdict(0.1, still_stale=True)[0] == "OK"
    assert len(said) == 1 and w.state() == (said[0], False)
    msgs.append(_status("/seat_sim", sim_time_s=1, drive_duration_s=5))   # a new drive
    assert w.state() == (None, False)


def test_the_status_line_names_what_is_going_on():
    c = dict(state_nonfinite=0, state_malformed=0, state_frame=0)
    base = dict(active=True, lifecycle="active", drive_ended=None, stale=False,
                waiting=False, answered_any=True, counters=c, law_name="lqr")
    assert controller_status(**base) == ("OK", "running lqr")
    # the bring-up (not active yet, no state asked yet) is no warning
    assert controller_status(**dict(base, active=False, lifecycle="inactive")) == (
        "OK", "lifecycle inactive: not answering states")
    assert controller_status(**dict(base, stale=True))[0] == "ERROR"
    assert controller_status(**dict(base, stale=True, waiting=True))[0] == "WARN"
    assert controller_status(**dict(base, stale=True, drive_ended="drive ended: x")) == \
        ("OK", "drive ended: x")
    assert controller_status(**dict(base, answered_any=False)) == ("OK",
                                                                   "waiting for seat/state")
    assert controller_status(**dict(base, counters=dict(c, state_frame=1)))[0] == "WARN"
