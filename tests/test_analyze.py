"""``seatstack analyze``: replay analysis of recorded bags.

Real parts only: one real drive recorded by ``seatstack run`` (module fixture, isolated ROS
domain from conftest), and bags written with the project's BagWriter from real
``rclpy.serialization.serialize_message`` messages (an offline-engine drive, a sine, a bench
with another topic layout). The fast numpy CDR decoder is checked against rclpy's
``deserialize_message``, and the recomputed a_w RMS against the live monitor (1 %), against an
independent reader (rosbags) and against the Wk magnitude of a sine.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from seat_control.comfort import StreamingComfort, evaluate, wk_magnitude_analog
from seat_sim.params import GRAVITY_M_S2
from seat_common.cdr import MAX_LAYOUTS
from seat_analysis.extract import load_run
from seat_analysis.fastbag import read_topics
from seat_analysis.metrics import comfort_result
from seat_common.bag import BagReader, BagWriter
from seatstack.cli import main as cli_main

T0 = 1_700_000_000_000_000_000  # ns since the epoch
MS = 1_000_000
IMU_T, STATE_T = "sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState"
CMD_T, TYRE_T = "geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/WrenchStamped"
F64_T, DIAG_T = "std_msgs/msg/Float64", "diagnostic_msgs/msg/DiagnosticArray"


# -- bag builders (real serialized messages) ----------------------------------------------
def _stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)


def _diag(name: str, values: dict) -> bytes:
    st = DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message="ok",
                          values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    return serialize_message(DiagnosticArray(status=[st]))


def write_drive(bag_dir: Path, accel: np.ndarray, x: np.ndarray | None = None,
                u: np.ndarray | None = None, *, imu_topic: str = "/seat/imu",
                frame: str = "seat_link", gravity: float = GRAVITY_M_S2,
                live: dict[str, str] | None = None, skip: set[int] = frozenset()) -> Path:
    """A 1 kHz drive as the graph records it: IMU (+ state, command, tyre, diagnostics and
    the live monitor's metrics, computed by the streaming core as the monitor does)."""
    live = {"aw_rms": "/comfort/aw_rms", "mtvv": "/comfort/mtvv", "vdv": "/comfort/vdv",
            "crest_factor": "/comfort/crest_factor"} if live is None else live
    sc = StreamingComfort(1000.0)
    with BagWriter(bag_dir, fsync=False) as w:
        w.add_topic(imu_topic, IMU_T)
        if x is not None:
            w.add_topic("/seat/state", STATE_T)
            w.add_topic("/bus/tyre_force", TYRE_T)
            w.add_topic("/seat/actuator_cmd", CMD_T)
        for topic in live.values():
            w.add_topic(topic, F64_T)
        w.add_topic("/diagnostics", DIAG_T)
        imu, st, ty, cmd = Imu(), JointState(), WrenchStamped(), Vector3Stamped()
        imu.header.frame_id = frame
        st.name = ["seat", "body", "wheel"]
        n = 0
        for k in range(accel.size):
            if k in skip:
                continue
            ns = T0 + k * MS
            _stamp(imu, ns)
            imu.linear_acceleration.z = float(accel[k] + gravity)
            w.write(imu_topic, serialize_message(imu), ns + 40_000, ns + 10_000)
            sc.push(float(accel[k]))
            n += 1
            if x is not None:
                _stamp(st, ns)
                st.position = [float(x[k, 0]), float(x[k, 2]), float(x[k, 4])]
                st.velocity = [float(x[k, 1]), float(x[k, 3]), float(x[k, 5])]
                st.effort = [float(x[k, 6]), 0.0, float(-1000.0 * x[k, 4])]
                w.write("/seat/state", serialize_message(st), ns + 50_000, ns + 10_000)
                _stamp(ty, ns)
                ty.wrench.force.z = st.effort[2]
                w.write("/bus/tyre_force", serialize_message(ty), ns + 60_000, ns + 10_000)
                _stamp(cmd, ns)
                cmd.vector.z = float(u[k])
                w.write("/seat/actuator_cmd", serialize_message(cmd),
                        ns + 300_000 + (k % 7) * 20_000, ns + 250_000)
            if n % 100 == 0 or k == accel.size - 1:
                m = sc.metrics()
                for name, topic in live.items():
                    v = getattr(m, name)
                    if v == v:
                        w.write(topic, serialize_message(Float64(data=float(v))),
                                ns + 90_000, ns + 90_000)
        end = T0 + accel.size * MS
        w.write("/diagnostics", _diag("seatstack: comfort", {"samples": n}), end, end)
        if x is not None:
            w.write("/diagnostics", _diag("seatstack: seat_sim", {
                "steps": accel.size, "published": n, "missed_steps": 0, "overruns": 0,
                "fail_passive_steps": 0, "latency_p50_ms": 0.4, "latency_p99_ms": 0.9}),
                end + 1, end + 1)
    return bag_dir


def fake_run_dir(root: Path, *, speed_kmh: float, controller: str, road: str = "B",
                 seconds: float = 3.0) -> Path:
    """A run directory like ``seatstack run`` writes, from the offline engine (real physics)."""
    from seat_study.engine import Scenario, run_scenario
    r = run_scenario(Scenario(road_class=road, speed_kmh=speed_kmh, duration_s=seconds,
                              distance_m=None, controller=controller))
    root.mkdir(parents=True)
    (root / "params.yaml").write_text(yaml.safe_dump({
        "road_profile": {"ros__parameters": {"road_class": road, "speed_kmh": speed_kmh,
                                             "seed": 0}},
        "lqr_controller": {"ros__parameters": {"controller": controller}}}))
    t = r.trajectory
    write_drive(root / "graph", t.accel, t.x, t.u)
    return root


def analyze(*args, capsys=None) -> tuple[int, str, str]:
    code = cli_main(["analyze", *map(str, args), "--quiet"])
    out, err = capsys.readouterr() if capsys is not None else ("", "")
    return code, out, err


# -- fixtures -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> Path:
    """One real drive of the node graph (processes, Fast DDS, the recorder's MCAP), in
    lockstep: the recorder and the monitor then get every sample by design, so what the
    monitor logged live and what the analysis recomputes from the bag agree whatever the
    load (in real time each may lose different samples on a starved machine)."""
    run_dir = tmp_path_factory.mktemp("analyze") / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "seatstack.cli", "run", "--duration", "3", "--bag",
         str(run_dir), "--quiet", "--no-offline", "--lockstep", "--no-rt"],
        capture_output=True, text=True, timeout=300)   # inherits the isolated domain
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return run_dir


@pytest.fixture(scope="module")
def passive_run(tmp_path_factory) -> Path:
    return fake_run_dir(tmp_path_factory.mktemp("analyze_passive") / "passive60",
                        speed_kmh=60.0, controller="passive")


# -- the fast decoder ---------------------------------------------------------------------
def _messages(rng: np.random.Generator, i: int) -> dict[str, object]:
    imu = Imu()
    imu.header.frame_id = "x" * (i % 11)              # every alignment of what follows
    _stamp(imu, T0 + i * MS + int(rng.integers(0, 999)))
    imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = \
        (float(v) for v in rng.normal(size=3))
    imu.orientation_covariance[0] = -1.0
    st = JointState()
    _stamp(st, T0 + i * MS)
    st.header.frame_id = "f" * (i % 5)
    st.name = ["seat", "body", "wheel"][: 3 - (i % 9 == 0)] if i % 4 else ["s", "b", "w"]
    k = len(st.name)
    st.position, st.velocity, st.effort = ([float(v) for v in rng.normal(size=k)]
                                           for _ in range(3))
    cmd = Vector3Stamped()
    _stamp(cmd, T0 + i * MS)
    cmd.header.frame_id = "seat_link"[: i % 10]
    cmd.vector.z = float(rng.uniform(-1, 1))
    ty = WrenchStamped()
    _stamp(ty, T0 + i * MS)
    ty.wrench.force.z = float(rng.normal() * 1e3)
    ty.wrench.torque.z = 7.0
    return {"/imu": imu, "/state": st, "/cmd": cmd, "/tyre": ty,
            "/f64": Float64(data=float(rng.normal()))}


_TYPES = {"/imu": IMU_T, "/state": STATE_T, "/cmd": CMD_T, "/tyre": TYRE_T, "/f64": F64_T}
_FIELDS = {
    "/imu": {"az": lambda m: m.linear_acceleration.z},
    "/state": {"position0": lambda m: m.position[0], "velocity1": lambda m: m.velocity[1],
               "effort2": lambda m: m.effort[2]},
    "/cmd": {"z": lambda m: m.vector.z},
    "/tyre": {"fz": lambda m: m.wrench.force.z},
    "/f64": {"data": lambda m: m.data},
}


@pytest.mark.parametrize("compression", [None, "zstd", "lz4"])
def test_fast_decoder_equals_rclpy_deserialize(tmp_path, compression):
    rng = np.random.default_rng(7)
    bag = tmp_path / "bag"
    split = 40_000 if compression is None else 0         # several files, merged in time order
    with BagWriter(bag, fsync=False, compression=compression, chunk_size_bytes=4096,
                   max_bag_size_bytes=split) as w:
        for t, ty in _TYPES.items():
            w.add_topic(t, ty)
        for i in range(400):
            for j, (t, m) in enumerate(_messages(rng, i).items()):
                w.write(t, serialize_message(m), T0 + i * MS + j)
    seen = []
    got = read_topics(bag, _TYPES, progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1][0] == seen[-1][1]
    classes = {"/imu": Imu, "/state": JointState, "/cmd": Vector3Stamped,
               "/tyre": WrenchStamped, "/f64": Float64}
    ref: dict[str, list] = {t: [] for t in _TYPES}
    logs: dict[str, list] = {t: [] for t in _TYPES}
    for m in BagReader(bag).messages():
        ref[m.topic].append(deserialize_message(m.data, classes[m.topic]))
        logs[m.topic].append(m.log_time_ns)
    for topic, msgs in ref.items():
        d = got[topic]
        assert d.count == len(msgs) == 400
        assert np.array_equal(d.log_ns, logs[topic])
        if topic == "/state":                  # JointStates with 2 joints are not usable
            want_ok = np.array([len(m.position) >= 3 for m in msgs])
            assert np.array_equal(d.ok, want_ok) and (~want_ok).any()
        else:
            assert d.ok.all()
        for name, get in _FIELDS[topic].items():
            want = np.array([get(m) if ok else np.nan for m, ok in zip(msgs, d.ok)])
            assert np.array_equal(d.columns[name], want, equal_nan=True), (topic, name)
        if topic != "/f64":
            ns = d.columns["stamp_sec"] * 10**9 + d.columns["stamp_nanosec"]
            want_ns = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                       for m, ok in zip(msgs, d.ok) if ok]
            assert ns[d.ok].tolist() == want_ns
    assert sorted(got["/imu"].frames) == sorted({"x" * (i % 11) for i in range(400)})


@pytest.mark.parametrize("layout", ["unchunked", "no_message_index", "zstd_default"])
def test_fast_reader_on_mcap_files_of_other_writers(tmp_path, layout):
    """MCAP written by the mcap library itself, as other tools do: without chunks, without
    message indexes (a record scan), or with its defaults."""
    from mcap.writer import CompressionType, IndexType, Writer

    from seat_common.bag.msgdefs import message_definition
    bag = tmp_path / "bag"
    bag.mkdir()
    kw = {"unchunked": {"use_chunking": False},
          "no_message_index": {"index_types": IndexType.CHUNK, "chunk_size": 2048,
                               "compression": CompressionType.NONE},
          "zstd_default": {"chunk_size": 4096}}[layout]
    msgs = []
    with open(bag / "bag_0.mcap", "wb") as fh:
        w = Writer(fh, **kw)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg",
                                message_definition("sensor_msgs/msg/Imu").encode())
        cid = w.register_channel("/seat/imu", "cdr", sid)
        for i in range(300):
            m = Imu()
            m.header.frame_id = "seat_link"
            _stamp(m, T0 + i * MS)
            m.linear_acceleration.z = 9.8 + 0.01 * i
            msgs.append(m)
            w.add_message(cid, log_time=T0 + i * MS + 5, data=serialize_message(m),
                          publish_time=T0 + i * MS)
        w.finish()
    d = read_topics(bag, {"/seat/imu": IMU_T})["/seat/imu"]
    assert d.columns["az"].tolist() == [m.linear_acceleration.z for m in msgs]
    assert d.log_ns.tolist() == [T0 + i * MS + 5 for i in range(300)]


def test_fast_decoder_many_layouts_falls_back_per_message(tmp_path):
    bag = tmp_path / "bag"
    n = 3 * MAX_LAYOUTS
    with BagWriter(bag, fsync=False) as w:
        w.add_topic("/imu", IMU_T)
        for i in range(n):
            m = Imu()
            m.header.frame_id = f"frame{i}"            # a new layout key per message
            m.linear_acceleration.z = float(i)
            w.write("/imu", serialize_message(m), T0 + i * MS)
    d = read_topics(bag, {"/imu": IMU_T})["/imu"]
    assert d.columns["az"].tolist() == [float(i) for i in range(n)] and len(d.frames) == n


@pytest.mark.ros
def test_load_run_fast_equals_rclpy_on_a_recorded_run(recorded_run):
    from rclpy_reference import load_run_rclpy
    fast, ref = load_run(recorded_run), load_run_rclpy(recorded_run)
    assert fast.accel.size > 1000
    for name in ("accel", "imu_stamp_ns", "imu_log_ns", "state_stamp_ns", "state_log_ns",
                 "state_publish_ns", "x", "tyre_dyn", "tyre_force_n", "cmd_stamp_ns",
                 "cmd_log_ns", "u"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert fast.metrics.keys() == ref.metrics.keys()
    assert fast.diagnostics == ref.diagnostics and fast.imu_frames == ["seat_link"]


@pytest.mark.ros
def test_long_drive_summary_reports_the_live_figures_of_the_full_one(recorded_run,
                                                                     monkeypatch):
    """seatstack run's bounded-memory summary of a long drive (summary._summarize_long)
    gives the same live a_w, MTVV, VDV, plant counters and sample count as the full summary
    of the same real run; it only leaves out the whole-bag checks."""
    import seat_analysis.summary as summary
    from seat_control.comfort import classify
    from seatstack.launch.graph import RunOptions
    opt = RunOptions(duration_s=3.0, lockstep=True, rt=False)
    full = summary.summarize_run(recorded_run, opt, offline=False)
    monkeypatch.setattr(summary, "LONG_DRIVE_S", 1.0)
    long = summary.summarize_run(recorded_run, opt)
    assert long["long_drive"] and "offline" not in long and long["aw_rms_replay"] is None
    assert "resim_rel_error" not in long
    assert long["aw_rms_monitor"] == full["aw_rms_monitor"] > 0
    d = load_run(recorded_run)
    assert long["mtvv"] == float(d.metrics["mtvv"][1][-1])
    assert long["vdv"] == float(d.metrics["vdv"][1][-1])
    assert long["comfort"] == classify(long["aw_rms_monitor"])
    assert long["sim"] == full["sim"]
    assert long["samples"] == full["samples"] == d.accel.size   # lockstep: every sample
    assert long["rates_hz"]["imu"] == pytest.approx(full["rates_hz"]["imu"], rel=0.01)


# -- the analysis -------------------------------------------------------------------------
@pytest.mark.ros
def test_analyze_recorded_run_and_comparison(recorded_run, passive_run, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = analyze(recorded_run, passive_run, "--out", out, capsys=capsys)
    assert code == 0, err
    for f in ("report.md", "report.html", "summary.json"):
        assert (out / f).stat().st_size > 500
    doc = json.loads((out / "summary.json").read_text())
    assert doc["schema"] == "seatstack.analyze/1" and len(doc["bags"]) == 2
    live_run, passive = doc["bags"]
    for e in doc["bags"]:
        for key in ("aw_rms", "aw_rms_monitor", "comfort", "timing", "signals", "figures",
                    "scenario", "notes", "roles"):
            assert key in e, key
        for key in ("mtvv", "vdv", "crest_factor", "mtvv_monitor", "rel_diff", "n_samples",
                    "fs_hz", "gravity_removed_m_s2", "comfort", "a8"):
            assert key in e["comfort"], key
        t = e["timing"]
        for key in ("state", "command", "latency_ms", "gaps", "plant"):
            assert t[key] is not None, key
        assert {"p50", "p99", "max"} <= set(t["latency_ms"]) and t["latency_ms"]["n"] > 0
        assert {"missed_steps", "overruns", "fail_passive_steps", "latency_p50_ms",
                "latency_p99_ms"} <= set(t["plant"])
        # recomputed from the raw accelerometer vs what the monitor logged live: within 1 %
        assert e["aw_rms"] == pytest.approx(e["aw_rms_monitor"], rel=0.01)
        assert e["comfort"]["agrees"] is True
        for name in e["figures"].values():
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert set(e["figures"]) == {"timeseries", "psd", "running_rms", "tyre_force",
                                     "timing"}
    # the recorded run: gravity removed, the real loop measured, scenario from params.yaml
    c = live_run["comfort"]
    assert c["gravity_removed_m_s2"] == GRAVITY_M_S2
    assert c["accel_mean_raw_m_s2"] == pytest.approx(GRAVITY_M_S2, abs=0.1)
    assert live_run["scenario"]["controller"] == "lqr"
    assert live_run["scenario"]["speed_kmh"] == 100.0
    assert live_run["timing"]["state"]["count"] == live_run["message_counts"]["state"]
    gaps = live_run["timing"]["gaps"]
    assert gaps["expected"] == gaps["received"] + gaps["missing"]
    # an independent reader (rosbags) and the ISO core give the same a_w RMS
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(recorded_run / "graph") as r:
        conns = [x for x in r.connections if x.topic == "/seat/imu"]
        acc = np.array([ts.deserialize_cdr(raw, x.msgtype).linear_acceleration.z
                        for x, _t, raw in r.messages(connections=conns)])
    assert live_run["aw_rms"] == pytest.approx(evaluate(acc - GRAVITY_M_S2, 1000.0).aw_rms,
                                               rel=1e-12)
    # the comparison (Fig. 7 / Fig. 8 style); the passive bag is the reference
    comp = doc["comparison"]
    assert comp["reference"] == passive["label"] == "B 60 km/h passive"
    assert [r["label"] for r in comp["rows"]] == [live_run["label"], passive["label"]]
    assert comp["rows"][1]["reduction_vs_reference"] == 0.0
    assert set(comp["figures"]) == {"compare_psd", "compare_running_rms", "compare_aw_rms"}
    for name in comp["figures"].values():
        assert (out / name).is_file()
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "## Comparison" in md and f"{live_run['aw_rms']:.4g}" in md
    assert html.count("data:image/png;base64,") == 13 and "<img src=\"B_" not in html
    assert f"{live_run['label']}: a_w RMS" in stdout


def test_recomputed_metrics_of_a_sine_match_the_wk_weighting(tmp_path):
    f_hz, amp = 4.0, 0.8
    t = np.arange(20_000) / 1000.0
    bag = write_drive(tmp_path / "sine", amp * np.sin(2 * np.pi * f_hz * t))
    res = comfort_result(load_run(bag))
    want = amp / math.sqrt(2) * float(wk_magnitude_analog(f_hz))
    assert res.metrics.aw_rms == pytest.approx(want, rel=0.01)
    assert res.metrics.crest_factor == pytest.approx(math.sqrt(2), rel=0.05)  # start transient
    assert res.rel_diff["aw_rms"] == pytest.approx(0.0, abs=1e-9)
    assert res.aw_rms_gapfilled is None and not res.notes
    # without removing g, the 0.4 Hz high-pass step would inflate it: say so, never silently
    loud = comfort_result(load_run(bag), gravity_m_s2=0.0)
    assert loud.metrics.aw_rms > 1.2 * want and any("no gravity" in n for n in loud.notes)


def test_gaps_are_counted_and_reported(tmp_path):
    t = np.arange(3000) / 1000.0
    skip = set(range(500, 520)) | {1500}
    bag = write_drive(tmp_path / "gappy", 0.5 * np.sin(2 * np.pi * 2 * t), skip=skip)
    res = comfort_result(load_run(bag))
    assert res.metrics.n_samples == 3000 - len(skip) and res.fs_hz == 1000.0
    assert res.aw_rms_gapfilled is not None and any("missing" in n for n in res.notes)
    from seat_analysis.timing import loop_timing
    g = loop_timing(load_run(bag)).summary["gaps"]
    assert (g["missing"], g["gap_count"], g["longest_gap_samples"]) == (21, 2, 20)
    assert g["gaps"] == [[500, 519], [1500, 1500]]


def test_remapped_topics_from_a_seat_with_another_layout(tmp_path, capsys):
    """A real seat's bag: accelerometer elsewhere, gravity-compensated, no state/command/tyre."""
    t = np.arange(2500) / 1000.0
    bag = write_drive(tmp_path / "rig", 0.6 * np.sin(2 * np.pi * 1.5 * t), imu_topic="/rig/accel",
                      frame="accel_link", gravity=0.0, live={"aw_rms": "/rig/aw_rms"})
    out = tmp_path / "out"
    code, _o, err = analyze(bag, "--out", out, "--topic", "imu=/rig/accel", "--topic",
                            "aw_rms=/rig/aw_rms", "--gravity", "0", "--label", "bench rig",
                            "--no-figures", capsys=capsys)
    assert code == 0, err
    e = json.loads((out / "summary.json").read_text())["bags"][0]
    assert e["label"] == "bench rig" and e["roles"]["imu"] == "/rig/accel"
    assert e["aw_rms"] == pytest.approx(e["aw_rms_monitor"], rel=0.01)
    assert e["comfort"]["gravity_removed_m_s2"] == 0.0 and e["imu_frames"] == ["accel_link"]
    assert e["timing"]["state"] is None and e["timing"]["latency_ms"] is None
    assert e["timing"]["gaps_source"] == "imu" and e["signals"]["command_u"] is None
    assert e["comfort"]["mtvv_monitor"] is None and e["comfort"]["rel_diff"]["mtvv"] is None
    assert any("no plant state" in n for n in e["notes"])
    assert "bench rig" in (out / "report.md").read_text()
    # the same bag analysed with the default gravity: a note, not a silent wrong number
    code, _o, err = analyze(bag, "--out", tmp_path / "out2", "--topic", "imu=/rig/accel",
                            "--no-figures", capsys=capsys)
    e2 = json.loads((tmp_path / "out2" / "summary.json").read_text())["bags"][0]
    assert code == 0 and any("gravity-compensated" in n for n in e2["notes"])


# -- bad input: one ERROR line, exit 2, never a traceback ---------------------------------
def _one_error(capsys, code: int, *needles: str) -> str:
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("ERROR: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _copy_graph(run: Path, dst: Path) -> Path:
    shutil.copytree(run / "graph", dst)
    return next(dst.glob("*.mcap"))


@pytest.mark.ros
def test_truncated_mcap(recorded_run, tmp_path, capsys):
    mcap = _copy_graph(recorded_run, tmp_path / "bag")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    code = cli_main(["analyze", str(tmp_path / "bag"), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "truncated", "seatstack bag recover")


@pytest.mark.parametrize("where", [0.5, 0.93])
@pytest.mark.ros
def test_corrupt_chunk_in_mcap(recorded_run, tmp_path, capsys, where):
    """48 bytes inverted inside the records of a chunk holding accelerometer samples (footer
    and indexes intact): the chunk's CRC (or the record check) catches it. Inverted, not
    zeroed: an Imu record is mostly zero covariances, and zeroing zeros changes nothing."""
    from mcap.reader import make_reader
    mcap = _copy_graph(recorded_run, tmp_path / "bag")
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    imu_id = next(i for i, c in summary.channels.items() if c.topic == "/seat/imu")
    chunk = next(c for c in summary.chunk_indexes if imu_id in c.message_index_offsets)
    at = chunk.chunk_start_offset + int(where * chunk.chunk_length)
    data = bytearray(mcap.read_bytes())
    before = bytes(data[at:at + 48])
    data[at:at + 48] = bytes(b ^ 0xFF for b in before)
    assert bytes(data[at:at + 48]) != before
    mcap.write_bytes(bytes(data))
    code = cli_main(["analyze", str(tmp_path / "bag"), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "corrupt", "seatstack bag recover")


def test_bag_without_accelerometer_lists_its_topics(tmp_path, capsys):
    with BagWriter(tmp_path / "bag", fsync=False) as w:
        w.add_topic("/seat/state", STATE_T)
        w.write("/seat/state", serialize_message(JointState()), T0)
    code = cli_main(["analyze", str(tmp_path / "bag"), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "no accelerometer topic '/seat/imu'", "/seat/state",
               "--topic imu=")


def test_empty_bag(tmp_path, capsys):
    with BagWriter(tmp_path / "bag", fsync=False) as w:
        w.add_topic("/seat/imu", IMU_T)
    code = cli_main(["analyze", str(tmp_path / "bag"), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "holds no messages")


@pytest.mark.ros
def test_remapped_topic_of_the_wrong_type(recorded_run, tmp_path, capsys):
    code = cli_main(["analyze", str(recorded_run), "--out", str(tmp_path / "o"),
                     "--topic", "imu=/seat/state"])
    _one_error(capsys, code, "/seat/state", "sensor_msgs/msg/JointState",
               "expected sensor_msgs/msg/Imu")


@pytest.mark.ros
def test_bad_topic_arguments(recorded_run, tmp_path, capsys):
    code = cli_main(["analyze", str(recorded_run), "--out", str(tmp_path / "o"),
                     "--topic", "imu"])
    _one_error(capsys, code, "ROLE=NAME")
    code = cli_main(["analyze", str(recorded_run), "--out", str(tmp_path / "o"),
                     "--topic", "seat=/x"])
    _one_error(capsys, code, "unknown role 'seat'")


def test_path_that_does_not_exist(tmp_path, capsys):
    code = cli_main(["analyze", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "does not exist")


@pytest.mark.ros
def test_out_not_writable(recorded_run, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = cli_main(["analyze", str(recorded_run), "--out", str(blocker)])
    _one_error(capsys, code, "is not a directory")
    code = cli_main(["analyze", str(recorded_run), "--out", str(blocker / "sub")])
    _one_error(capsys, code, "not writable")


def test_record_shorter_than_one_second(tmp_path, capsys):
    bag = write_drive(tmp_path / "short", np.zeros(400))
    code = cli_main(["analyze", str(bag), "--out", str(tmp_path / "o")])
    _one_error(capsys, code, "400 accelerometer samples", "at least 1 s")


def test_foxglove_layout_plots_fields_of_the_contract():
    """Every series of the shipped Foxglove layout names a recorded topic and a real field."""
    import importlib
    import re

    from seat_common.interfaces import RECORDED_TOPICS
    root = Path(__file__).resolve().parents[1]
    layout = json.loads((root / "ros2_ws/src/seatstack/foxglove/seatstack_layout.json")
                        .read_text())
    types = {"/" + t.lstrip("/"): ty for t, ty in RECORDED_TOPICS.items()}
    panels = set(layout["configById"])
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) >= 6
    for path in paths:
        topic, fields = re.fullmatch(r"(/[\w/]+)\.(.+)", path).groups()
        pkg, _, name = types[topic].split("/")
        obj = getattr(importlib.import_module(f"{pkg}.msg"), name)()
        if topic == "/seat/state":
            obj.effort = [0.0, 0.0, 0.0]
        for part in re.findall(r"\w+|\[\d+\]", fields):
            obj = obj[int(part[1:-1])] if part.startswith("[") else getattr(obj, part)
        assert isinstance(obj, float), path
    leaves = re.findall(r'"((?:Plot|DiagnosticSummary)![^"]+)"', json.dumps(layout["layout"]))
    assert set(leaves) == panels
