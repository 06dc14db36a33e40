"""The real actuator driver node against the emulator: real processes, real UDP and pty, real
rclpy + Fast DDS on the isolated domain of conftest.py, recorded with the recorder node.

One UDP drive carries every link fault in turn (the emulator's fault injector damages the
frames it sends, between two sample times): corrupted CRCs, dropped frames, reordered
sequence numbers; then the controller and finally the emulator are killed with SIGKILL.
Each fault must be detected, counted on /diagnostics, and the actuator must go passive.

What the actuator applied is read from the driver's record, ``/seat/applied``: for every
sample, the u the device reports it applied over the step into the next one (``applied_u``,
float32) and why (passive when the device's flags say so: its watchdog, a passive command,
not active). That u is checked against the physics independently (the emulator's plant
state: F_a[k+1] = a F_a[k] + b u[k]). The record's fresh / held reasons and ages are the
driver's inference from the newest command it forwarded, not the device's (the measurement
frame does not say which command the device applied), so the tests do not rely on them.

That drive runs at 250 Hz with every timeout at 10 samples (40 ms), so that the closed loop
still closes on a 2-core box shared with other test runs: the mechanisms under test count
samples and frames, not milliseconds, and so do the assertions. The serial drive runs at the
default 1 kHz.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from seat_common.interfaces import APPLIED_PASSIVE
from seat_sim.params import GRAVITY_M_S2, TABLE1
from seat_analysis.extract import load_run
from seat_hardware.secure import write_key_file

pytestmark = pytest.mark.ros

RATE_HZ = 250.0
DT = 1.0 / RATE_HZ
DT_NS = int(round(DT * 1e9))
TIMEOUT_S = 10 * DT                      # the 10-sample command timeout and watchdog
A_DECAY = math.exp(-DT / TABLE1.Ta)
B_GAIN = TABLE1.ka * (1.0 - A_DECAY)
#: fault phases [s of device time]: (kind, start, end)
PHASES = (("corrupt", 1.5, 2.1), ("drop", 3.1, 3.7), ("reorder", 4.7, 5.3))
KILL_CONTROLLER_S = 7.0
KILL_EMULATOR_S = 8.0

SIM_TOPICS = {
    "/seat/imu": "sensor_msgs/msg/Imu",
    "/seat/state": "sensor_msgs/msg/JointState",
    "/seat/actuator_cmd": "geometry_msgs/msg/Vector3Stamped",
    "/seat/applied": "geometry_msgs/msg/Vector3Stamped",
    "/bus/tyre_force": "geometry_msgs/msg/WrenchStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def _key(tmp: Path) -> str:
    """A new device key file (mode 0600) for the emulator and the driver."""
    path = tmp / "device.key"
    write_key_file(path)
    return str(path)


def _log(tmp: Path, name: str):
    return open(tmp / f"{name}.log", "w")


def _wait_for(path: Path, pattern: str, proc, timeout: float = 90.0) -> re.Match:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(pattern, path.read_text())
        if m:
            return m
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"{pattern!r} not found in {path.name}:\n{path.read_text()}")


def _params(tmp: Path, driver: dict, controller: dict, topics: list[str]) -> Path:
    pf = tmp / "params.yaml"
    pf.write_text(yaml.safe_dump({
        "seat_driver": {"ros__parameters": {"min_subscribers": 1, **driver}},
        "lqr_controller": {"ros__parameters": controller},
        "recorder": {"ros__parameters": {"bag_dir": str(tmp / "graph"), "topics": topics}},
    }))
    return pf


def _start_graph(procs, tmp: Path, pf: Path):
    common = ["--ros-args", "--params-file", str(pf)]
    out = {}
    for name, mod in (("recorder", "seat_telemetry.nodes.recorder_node"),
                      ("controller", "seat_control.nodes.controller_node"),
                      ("driver", "seat_hardware.nodes.driver_node")):
        out[name] = procs.python("-m", mod, *common, stdout=_log(tmp, name),
                                 stderr=subprocess.STDOUT)
    return out


def _statuses(run, name: str, level: int | None = None):
    return [(t, st) for t, st in run.diagnostics if st["name"].endswith(name)
            and (level is None or st["level"] == level)]


def _record(run):
    """The driver's record (/seat/applied): sample index k (from the first state's stamp) of
    each step k -> k+1, the u the device reports it applied over it, and whether the device
    was passive then."""
    k = (run.applied_stamp_ns - run.state_stamp_ns[0]) // DT_NS
    return k, run.applied_u, run.applied_why == APPLIED_PASSIVE


def _sent(run) -> dict[int, float]:
    """What the controller sent (the recorder's copy), by the sample it answers, as the
    device sees it: the force setpoint F = k_a u goes out as float32, u = F / k_a comes back
    as float32."""
    k = (run.cmd_stamp_ns - run.state_stamp_ns[0]) // DT_NS
    u = np.float32(np.float32(run.u * TABLE1.ka) / TABLE1.ka)
    return {int(a): float(b) for a, b, n in zip(k, u, run.cmd_notice) if not n}


@pytest.fixture(scope="module")
def udp_drive(tmp_path_factory):
    """Emulator + driver + LQR controller + recorder over UDP, with every link fault."""
    from conftest import ProcessGroup
    tmp = tmp_path_factory.mktemp("driver_udp")
    procs = ProcessGroup()
    try:
        faults = [f"--fault={kind}:0.3:{t0}:{t1}" for kind, t0, t1 in PHASES]
        key = _key(tmp)
        emu = procs.python("-m", "seat_hardware.emulator", "--port", "0", "--key-file", key,
                           "--rate-hz", str(RATE_HZ), "--watchdog-ms", str(TIMEOUT_S * 1e3),
                           "--road-class", "C", "--seed", "1", "--speed", "60",
                           *faults, "--fault-seed", "2", stdout=_log(tmp, "emulator"),
                           stderr=subprocess.STDOUT)
        port = int(_wait_for(tmp / "emulator.log", r"listening on udp 127\.0\.0\.1:(\d+)",
                             emu).group(1))
        topics = [f"{t}:{ty}" for t, ty in SIM_TOPICS.items()]
        driver = {"port": port, "rate_hz": RATE_HZ, "command_timeout_s": TIMEOUT_S,
                  "link_timeout_s": 0.2, "link_window_frames": 100, "key_file": key}
        pf = _params(tmp, driver, {"controller": "lqr", "state_timeout_s": TIMEOUT_S},
                     topics)
        g = _start_graph(procs, tmp, pf)
        _wait_for(tmp / "emulator.log", r"stepping", emu)
        t0 = time.monotonic()
        time.sleep(max(0.0, t0 + KILL_CONTROLLER_S - time.monotonic()))
        g["controller"].send_signal(signal.SIGKILL)
        time.sleep(max(0.0, t0 + KILL_EMULATOR_S - time.monotonic()))
        emu.send_signal(signal.SIGKILL)
        time.sleep(1.5)                      # the driver notices the silence
        drv = g["driver"]
        drv.send_signal(signal.SIGINT)
        drv_rc = drv.wait(timeout=20)
        time.sleep(0.5)
        g["recorder"].send_signal(signal.SIGINT)
        rec_rc = g["recorder"].wait(timeout=20)
        yield tmp, drv_rc, rec_rc, load_run(tmp)
    finally:
        procs.stop_all()


def test_driver_publishes_the_simulators_topics_and_types(udp_drive):
    tmp, drv_rc, rec_rc, run = udp_drive
    assert drv_rc == 0, (tmp / "driver.log").read_text()
    assert rec_rc == 0
    for topic, ty in SIM_TOPICS.items():
        assert run.topics.get(topic) == ty, (topic, run.topics)
    ds = np.diff(run.state_stamp_ns)          # stamps t0 + k dt of the device's counter
    assert np.all(ds > 0) and np.all(ds % DT_NS == 0)
    assert run.imu_frame == "seat_link"
    # REP 145: specific force, gravity included; it is the plant's seat acceleration
    from seat_sim.discrete import discretize
    ca = discretize(TABLE1, DT).Ca
    np.testing.assert_allclose(run.accel, run.x @ ca + GRAVITY_M_S2, rtol=0, atol=2e-5)
    assert len(run.tyre_dyn) == len(run.state_stamp_ns)
    drv = _statuses(run, "seat_driver")[-1][1]["values"]
    # the recorder got every state and IMU sample the driver published
    assert len(run.state_stamp_ns) == int(drv["published"]) == len(run.imu_t)
    # ... and the record of every step into a published sample (measurement k carries the
    # u applied over the step into k: the record of step k - 1)
    assert np.array_equal(run.applied_stamp_ns, run.state_stamp_ns[1:] - DT_NS)
    assert int(drv["frames_rx"]) > 1000
    assert 0 < int(drv["cmd_sent"]) <= int(drv["cmd_received"])


def test_the_record_is_what_the_actuator_force_shows(udp_drive):
    """The device's reported u over each step is the one the emulator's plant integrated
    (F_a[k+1] = a F_a[k] + b u[k]; the report is float32), and it is 0 whenever the device
    said it was passive."""
    _tmp, _rc, _rr, run = udp_drive
    k, u, passive = _record(run)
    ks = (run.state_stamp_ns - run.state_stamp_ns[0]) // DT_NS
    fa = run.x[:, 6]
    row = {int(a): i for i, a in enumerate(ks)}
    pairs = [(i, row[int(a)], row[int(a) + 1]) for i, a in enumerate(k)
             if int(a) in row and int(a) + 1 in row]
    assert len(pairs) > 0.9 * len(k)
    i, r0, r1 = (np.array(v) for v in zip(*pairs))
    u_phys = (fa[r1] - A_DECAY * fa[r0]) / B_GAIN
    err = np.abs(u_phys - u[i])
    assert err.max() <= 1e-6, f"k = {int(k[i][np.argmax(err)])}: {err.max():.3g}"
    assert np.all(u[passive] == 0.0)
    print(f"\nrecord vs force: {len(pairs)} steps, max |du| {err.max():.1e}; passive on "
          f"{int(passive.sum())} of {len(k)} steps")


def test_commands_reach_the_emulator_and_drive_the_actuator(udp_drive):
    _tmp, _rc, _rr, run = udp_drive
    k, u, passive = _record(run)
    by_k = _sent(run)
    # controlled driving: before the controller is killed, outside the fault phases, and
    # from the first command the recorder holds (the driver may start stepping before the
    # recorder's command subscription has matched the controller: those commands were sent
    # but are not in the bag, so they cannot be compared)
    window = (k < (KILL_CONTROLLER_S - 0.2) / DT) & (k >= min(by_k))
    for _kind, t0, t1 in PHASES:
        window &= (k < t0 / DT) | (k >= (t1 + 0.6) / DT)
    active = window & ~passive
    # the premise of the drive (250 Hz, 40 ms timeouts): the loop closes on this box, some
    # answer reaches the device within the timeout at least once in those seconds
    assert active.any(), "the device applied no command of the controller"
    # every u the device applied while not passive is one the controller sent: for that
    # sample or an earlier one (held while newer answers were late; the device refuses a
    # command 10 samples old and holds one at most 10 samples past its arrival, a few more
    # when it catches up after an overrun)
    unexplained = [(int(kk), float(ua)) for kk, ua in zip(k[active], u[active])
                   if not any(abs(by_k.get(int(kk) - d, math.inf) - ua) <= 1e-6
                              for d in range(0, 30))]
    assert not unexplained, f"{len(unexplained)} of {int(active.sum())}: {unexplained[:5]}"
    print(f"\ncontrolled steps: {int(active.sum())} of {int(window.sum())} applied a "
          f"controller command, max |u| {np.abs(u[active]).max():.3f}")


@pytest.mark.parametrize("kind,t0,t1", PHASES)
def test_link_faults_are_detected_counted_and_make_the_actuator_passive(udp_drive, kind,
                                                                        t0, t1):
    tmp, _rc, _rr, run = udp_drive
    k, u, passive = _record(run)
    # one ERROR on /diagnostics names the fault: the link-quality window counts frames, so
    # it is declared while the driver handles the phase's frames (device time, the
    # status's sim_time_s), whatever the wall clock did
    errors = [st for _t, st in _statuses(run, "seat_driver", 2)
              if st["message"].startswith("link fault")
              and t0 <= float(st["values"]["sim_time_s"]) <= t1 + 0.3]
    assert errors, [(st["message"], st["values"].get("sim_time_s"))
                    for _t, st in _statuses(run, "seat_driver", 2)]
    word = {"corrupt": "corrupt", "drop": "lost", "reorder": "reordered"}[kind]
    counts = [int(re.search(rf"(\d+) {word}", st["message"]).group(1)) for st in errors]
    assert max(counts) > 0, [st["message"] for st in errors]
    # from then on the driver withholds the controller's commands and commands passive with
    # every measurement; the device holds the passive command (it refuses any older one)
    # until a newer command comes, i.e. until the link is good again, which takes 98 good
    # frames in a row: not before the phase ends. So once the device is passive it stays so
    # for the rest of the phase, on every step the record holds
    k_err = int(round(float(errors[0]["values"]["sim_time_s"]) / DT))
    k_end = int(t1 / DT)
    p = np.flatnonzero(passive & (k >= k_err) & (k < (t1 + 0.6) / DT))
    assert p.size, f"{kind}: the device was never passive after the fault was declared"
    k_p = int(k[p[0]])
    stretch = (k >= k_p) & (k < k_end)
    assert np.all(passive[stretch]) and np.all(u[stretch] == 0.0), kind
    # ... and active again once the link quality is back (before the next phase or the kill)
    nxt = [a for _k, a, _b in PHASES if a > t1] + [KILL_CONTROLLER_S]
    after = (k >= t1 / DT) & (k < min(nxt) / DT)
    assert np.any(after & ~passive & (u != 0.0)), kind
    assert (tmp / "driver.log").read_text().count("link quality restored") >= len(PHASES)
    v = _statuses(run, "seat_driver")[-1][1]["values"]
    total = {"corrupt": "crc_errors", "drop": "seq_lost", "reorder": "seq_reordered"}[kind]
    assert int(v[total]) > 10
    assert int(v["link_fault_events"]) >= len(PHASES)
    assert int(v["passive_sent"]) > 50
    print(f"\n{kind}: declared at {float(errors[0]['values']['sim_time_s']) - t0:.3f} s into "
          f"the phase (device time), the device passive from {(k_p * DT) - t0:.3f} s; "
          f"{int(stretch.sum())} passive steps recorded until the phase ended")


def test_a_dead_controller_makes_the_actuator_passive_within_the_timeout(udp_drive):
    tmp, _rc, _rr, run = udp_drive
    k, u, passive = _record(run)
    # after the controller's SIGKILL the actuator applies u = 0 on every step to the end
    # (the driver's command timeout commands passive, the device's watchdog does so by
    # itself): find the last step that applied a command
    applied = np.flatnonzero(~passive)
    assert applied.size
    last = int(applied[-1])
    assert k[last] >= PHASES[-1][2] / DT, "the controller did not drive after the last fault"
    assert np.all(passive[last + 1:]) and np.all(u[last + 1:] == 0.0)
    assert int(k[-1]) - int(k[last]) > 0.5 / DT        # passive until the emulator died
    # the driver's command timeout: ERROR at 10 samples (40 ms) since its newest command
    stale = [st for _t, st in _statuses(run, "seat_driver", 2)
             if st["message"].startswith("stale command")]
    assert stale and int(stale[-1]["values"]["stale_events"]) >= 1
    ages = [float(re.search(r"for ([\d.]+) ms", st["message"]).group(1)) for st in stale
            if re.search(r"for ([\d.]+) ms", st["message"])]
    assert ages and min(ages) >= 10 * DT * 1e3 - 1e-9, ages
    # the device's watchdog, in its own log: it never trips before 10 samples past the
    # sample its newest command answered (it counts from the command frame's arrival)
    trips = [(int(a), int(b)) for a, b in re.findall(
        r"watchdog tripped at sample (\d+) \(newest command answers sample (-?\d+)\)",
        (tmp / "emulator.log").read_text())]
    assert all(a - b >= 10 for a, b in trips), trips
    by_k = _sent(run)
    last_sent = max(by_k)
    print(f"\ndead controller: last command sent for sample {last_sent}, applied last on "
          f"step {int(k[last])}, u = 0 from step {int(k[last]) + 1} "
          f"({int(k[last]) + 1 - last_sent} samples after the last command in the bag); "
          f"device watchdog trips {trips[-3:]}")


def test_a_killed_emulator_is_a_lost_link(udp_drive):
    tmp, _rc, _rr, run = udp_drive
    final = _statuses(run, "seat_driver")[-1][1]
    assert final["level"] == 2 and final["message"].startswith("link lost"), final
    v = final["values"]
    assert int(v["link_lost_events"]) >= 1
    # the last state is about when the emulator died; the driver kept running, commanded
    # passive and exited cleanly on SIGINT
    assert (run.state_stamp_ns[-1] - run.state_stamp_ns[0]) * 1e-9 > KILL_CONTROLLER_S
    assert "Traceback" not in (tmp / "driver.log").read_text()


def test_serial_pty_drive_without_plant_state(tmp_path, procs):
    """The serial path with a device that sends only what a real seat measures: /seat/state
    carries NaN where nothing is measured, /bus/tyre_force is not published, the raw
    measurements are; garbage on the line is skipped without losing a frame (a frame is
    lost only when the line was full and the emulator could not write it); the driver ends
    by itself when the device reports the end of the drive. In lockstep (emulator, driver
    and controller), so that the recorder keeps every sample by design: the driver lets its
    reliable readers catch up every 250 samples and at the end."""
    tty = tmp_path / "seat_tty"
    key = _key(tmp_path)
    emu = procs.python("-m", "seat_hardware.emulator", "--transport", "pty", "--key-file", key,
                       "--pty-link", str(tty), "--duration-s", "2.0", "--no-state",
                       "--lockstep", "--fault", "garbage:0.1",
                       stdout=_log(tmp_path, "emulator"), stderr=subprocess.STDOUT)
    _wait_for(tmp_path / "emulator.log", r"pty: (\S+)", emu)
    topics = [f"{t}:{ty}" for t, ty in SIM_TOPICS.items()] + [
        "/seat/stroke:sensor_msgs/msg/JointState", "/bus/floor_imu:sensor_msgs/msg/Imu"]
    pf = _params(tmp_path, {"transport": "serial", "device": str(tty), "publish_raw": True,
                            "lockstep": True, "key_file": key},
                 {"controller": "passive", "lockstep": True}, topics)
    g = _start_graph(procs, tmp_path, pf)
    assert g["driver"].wait(timeout=180) == 0, (tmp_path / "driver.log").read_text()
    assert emu.wait(timeout=10) == 0
    time.sleep(0.5)
    g["recorder"].send_signal(signal.SIGINT)
    assert g["recorder"].wait(timeout=20) == 0
    run = load_run(tmp_path)
    assert "/bus/tyre_force" not in run.topics
    assert run.topics["/seat/stroke"] == "sensor_msgs/msg/JointState"
    assert run.topics["/bus/floor_imu"] == "sensor_msgs/msg/Imu"
    assert np.isnan(run.x[:, [0, 1, 2, 3, 4, 5]]).all() and np.isfinite(run.x[:, 6]).all()
    assert np.mean(run.accel) == pytest.approx(GRAVITY_M_S2, abs=0.2)
    ds = np.diff(run.state_stamp_ns)
    assert np.all(ds > 0) and np.all(ds % 1_000_000 == 0)
    assert (run.state_stamp_ns[-1] - run.state_stamp_ns[0]) <= 2000 * 1_000_000
    v = _statuses(run, "seat_driver")[-1][1]["values"]
    emu_summary = json.loads(re.search(r"summary (\{.*\})",
                                       (tmp_path / "emulator.log").read_text()).group(1))
    assert int(v["garbage_bytes"]) > 0
    assert int(v["seq_lost"]) <= emu_summary["send_errors"]
    # every sample from the first one recorded to the end of the drive (the recorder
    # subscribes to each topic once it discovers its publisher; from then on, lockstep loses
    # nothing), and the record of every step into a published sample, to the last
    assert np.all(ds == 1_000_000) and int(v["published"]) >= len(run.state_stamp_ns) > 500
    assert np.all(np.diff(run.applied_stamp_ns) == 1_000_000)
    assert run.applied_stamp_ns[-1] == run.state_stamp_ns[-1] - 1_000_000
    # a passive controller: u = 0 on each
    assert np.all(run.applied_u == 0.0)
    assert "EMULATED" not in v["hw_flags"]
    assert "reports the end of the drive" in (tmp_path / "driver.log").read_text()


V1 = ["-p", "insecure_link:=true"]


@pytest.mark.parametrize("args,match", [
    (["-p", "transport:=can"], "parameter transport must be one of udp, serial"),
    (["-p", "transport:=serial"], "parameter device must name the serial device"),
    (["-p", "transport:=serial", "-p", "device:=/nonexistent/tty", *V1],
     "cannot open serial device '/nonexistent/tty'"),
    (["-p", "force_limit_n:=900.0"], "parameter force_limit_n must be <= ka"),
    (["-p", "prot:=5"], "unknown parameter 'prot'"),
    ([], "parameter key_file is required"),                 # and it names seatstack keygen
    (["-p", "key_file:=/nonexistent/device.key"], "no such file (make one with `seatstack "
     "keygen /nonexistent/device.key`"),
    (["-p", "key_file:=LOOSE"], "mode 0644 lets group or others read or write it; refused"),
])
def test_bad_driver_parameters_are_one_line_errors(procs, tmp_path, args, match):
    loose = Path(_key(tmp_path))
    os.chmod(loose, 0o644)
    args = [a.replace("LOOSE", str(loose)) for a in args]
    p = procs.python("-m", "seat_hardware.nodes.driver_node", "--ros-args", *args)
    assert p.wait(timeout=60) == 2
    err = p.stderr.read().strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ERROR:") and match in err[0], err
    if not args:
        assert "seatstack keygen" in err[0]
    assert loose.read_text().strip() not in p.stdout.read() + "\n".join(err)


def test_the_managed_driver_moves_the_seat_only_while_active(tmp_path, procs):
    """``seat_driver`` with ``autostart: false`` (as ``seatstack run --plant driver`` starts
    it): unconfigured and configured, the device is found but not stepped (it waits for
    HOST_READY); active, the controller's commands apply; inactive, the driver's record says
    ``inactive`` and the device applies u = 0 (at the latest after its watchdog's 10
    samples, whatever the link's delay); cleanup closes the link, and a new configure and
    activate drive the seat again. Each assertion is on a node's state or on the record."""
    from lifecycle_client import AppliedRecord, transition
    from seat_common.interfaces import APPLIED_FRESH, APPLIED_INACTIVE
    from seatstack.commands._graph_client import client
    key = _key(tmp_path)
    emu = procs.python("-m", "seat_hardware.emulator", "--port", "0", "--rate-hz",
                       str(RATE_HZ), "--watchdog-ms", str(TIMEOUT_S * 1e3), "--road-class",
                       "C", "--seed", "1", "--speed", "60", "--wait-host-s", "600",
                       "--key-file", key,
                       stdout=_log(tmp_path, "emulator"), stderr=subprocess.STDOUT)
    port = int(_wait_for(tmp_path / "emulator.log", r"listening on udp 127\.0\.0\.1:(\d+)",
                         emu).group(1))
    driver = {"port": port, "rate_hz": RATE_HZ, "command_timeout_s": TIMEOUT_S,
              "link_timeout_s": 0.2, "autostart": False, "min_subscribers": 0,
              "key_file": key}
    pf = _params(tmp_path, driver, {"controller": "lqr", "state_timeout_s": TIMEOUT_S},
                 ["/seat/applied:geometry_msgs/msg/Vector3Stamped"])
    common = ["--ros-args", "--params-file", str(pf)]
    drv_log, emu_log = tmp_path / "driver.log", tmp_path / "emulator.log"
    for name, mod in (("controller", "seat_control.nodes.controller_node"),
                      ("driver", "seat_hardware.nodes.driver_node")):
        procs.python("-m", mod, *common, stdout=_log(tmp_path, name), stderr=subprocess.STDOUT)
    rec = AppliedRecord()
    try:
        with client() as svc:
            rec.svc = svc
            _wait_for(drv_log, r"lifecycle: unconfigured; waiting for configure", emu)
            assert transition(rec, "seat_driver", "configure") == "unconfigured -> inactive"
            _wait_for(drv_log, r"actuator controller found", emu)
            assert "stepping" not in emu_log.read_text(), "the device stepped while inactive"
            assert rec.array().size == 0
            assert transition(rec, "seat_driver", "activate") == "inactive -> active"
            rec.wait_for(lambda a: int((a[:, 1] == APPLIED_FRESH).sum()) >= 50, 120,
                         "50 fresh commands applied")

            assert transition(rec, "seat_driver", "deactivate") == "active -> inactive"
            a = rec.wait_for(lambda a: int((a[:, 1] == APPLIED_INACTIVE).sum()) >= 50, 120,
                             "50 inactive steps")
            first = a[a[:, 1] == APPLIED_INACTIVE, 0].min()
            late = a[:, 0] >= first + 10 * DT_NS      # past the device's watchdog
            assert (a[late, 1] == APPLIED_INACTIVE).all(), np.unique(a[late, 1])
            assert (a[late, 2] == 0.0).all()
            assert not (a[a[:, 0] < first, 1] == APPLIED_INACTIVE).any()

            assert transition(rec, "seat_driver", "activate") == "inactive -> active"
            n0 = len(rec.array())
            rec.wait_for(lambda a: int((a[n0:, 1] == APPLIED_FRESH).sum()) >= 20, 120,
                         "fresh commands after re-activation")

            assert transition(rec, "seat_driver", "deactivate") == "active -> inactive"
            assert transition(rec, "seat_driver", "cleanup") == "inactive -> unconfigured"
            _wait_for(drv_log, r"link closed by cleanup", emu)
            assert transition(rec, "seat_driver", "configure") == "unconfigured -> inactive"
            assert transition(rec, "seat_driver", "activate") == "inactive -> active"
            n0 = len(rec.array())
            rec.wait_for(lambda a: int((a[n0:, 1] == APPLIED_FRESH).sum()) >= 20, 120,
                         "fresh commands over the link opened again")
            assert emu.poll() is None and procs.procs[-1].poll() is None
            assert transition(rec, "seat_driver", "shutdown") == "active -> finalized"
    finally:
        rec.close()
