"""``seatstack analyze`` on a fleet: many runs, grouped daily exposures, cache, parallel.

Real parts only: the fleet is written with the project's BagWriter (real MCAP) from real
``rclpy.serialization.serialize_message`` Imu and Float64 messages; the seat accelerations
are drives of the offline engine (real physics, 10-12 s each). Two seats, two days, two
drivers (one from the bag's metadata ``custom_data``, one missing), a namespaced run, a
plain bag directory and one truncated bag. Checked against numbers computed here
independently: the per-group A(8) and daily VDV by hand from the per-run a_w, VDV and
durations (not through ``daily_exposure``), one run's a_w and VDV from a ``rosbags`` read
of its bag, and one drive written whole against the same samples written as three bags.

The tests on a real ``dask.distributed`` LocalCluster (2 worker processes) are ``slow``;
the rest start no process (the serial backend runs in this process).
"""
from __future__ import annotations

import functools
import json
import math
import os
import shutil
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cluster_helpers import first_time, local_cluster
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from seat_common.bag import BagWriter
from seat_common.bag.metadata import read_metadata, write_metadata
from seat_control.comfort import StreamingComfort, evaluate
from seat_sim.params import GRAVITY_M_S2
from seat_analysis.fleet import analyze_fleet, comparable
from seat_analysis.fleet_run import FleetOptions, summarize_run
from seatstack.cli import main as cli_main
from seat_study.parallel import Backend

MS = 1_000_000
DAY1 = 1_798_329_600_000_000_000          # 2026-12-27T00:00:00Z [ns]
H = 3_600_000_000_000                    # one hour [ns]
T0_S = 28_800.0


# -- fleet builders (real serialized messages) ---------------------------------------------
def _engine_accel(road: str, speed_kmh: float, seconds: float) -> np.ndarray:
    from seat_study.engine import Scenario, run_scenario
    r = run_scenario(Scenario(road_class=road, speed_kmh=speed_kmh, duration_s=seconds,
                              distance_m=None, controller="lqr"))
    return np.asarray(r.trajectory.accel, dtype=float)


def write_bag(bag_dir: Path, accel: np.ndarray, t0_ns: int, *, k0: int = 0,
              ns: str = "", live: bool = True, custom: dict | None = None) -> Path:
    """A 1 kHz accelerometer (+ the live monitor's a_w RMS) bag; sample k is stamped
    ``t0_ns + (k0 + k) ms`` and logged 40 us later."""
    imu_topic = f"{ns}/seat/imu"
    sc = StreamingComfort(1000.0)
    with BagWriter(bag_dir, fsync=False) as w:
        w.add_topic(imu_topic, "sensor_msgs/msg/Imu")
        if live:
            w.add_topic(f"{ns}/comfort/aw_rms", "std_msgs/msg/Float64")
        imu = Imu()
        imu.header.frame_id = "seat_link"
        for k, a in enumerate(accel):
            t = t0_ns + (k0 + k) * MS
            imu.header.stamp.sec, imu.header.stamp.nanosec = divmod(t, 10**9)
            imu.linear_acceleration.z = float(a + GRAVITY_M_S2)
            w.write(imu_topic, serialize_message(imu), t + 40_000, t + 10_000)
            if live:
                sc.push(float(a))
                if (k + 1) % 500 == 0:
                    w.write(f"{ns}/comfort/aw_rms",
                            serialize_message(Float64(data=float(sc.metrics().aw_rms))),
                            t + 90_000, t + 90_000)
    if custom:
        md = read_metadata(bag_dir)
        write_metadata(bag_dir, replace(md, custom_data=dict(custom)))
    return bag_dir


def run_dir(root: Path, accel: np.ndarray, t0_ns: int, *, controller: str = "lqr",
            road: str = "B", speed_kmh: float = 60.0, **kw) -> Path:
    """A run directory as ``seatstack run`` writes it: params.yaml and graph/."""
    root.mkdir(parents=True)
    (root / "params.yaml").write_text(yaml.safe_dump({
        "road_profile": {"ros__parameters": {"road_class": road, "speed_kmh": speed_kmh,
                                             "seed": 0}},
        "lqr_controller": {"ros__parameters": {"controller": controller}}}))
    write_bag(root / "graph", accel, t0_ns, **kw)
    return root


@pytest.fixture(scope="module")
def drives() -> dict[str, np.ndarray]:
    return {"B60": _engine_accel("B", 60.0, 12.0), "C80": _engine_accel("C", 80.0, 12.0),
            "D50": _engine_accel("D", 50.0, 12.0)}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, drives) -> Path:
    root = tmp_path_factory.mktemp("fleet") / "fleet"
    s1, s2 = root / "seat=1", root / "seat=2"
    run_dir(s1 / "2026-12-27" / "run_a", drives["B60"][:10_000], DAY1 + 8 * H,
            custom={"driver": "anna"})
    run_dir(s1 / "2026-12-27" / "run_b", drives["C80"], DAY1 + 23 * H + H // 2,
            controller="passive", road="C", speed_kmh=80.0, custom={"driver": "anna"})
    run_dir(s1 / "2026-12-28" / "run_c", drives["D50"], DAY1 + 24 * H + 9 * H,
            road="D", speed_kmh=50.0, custom={"driver": "bob"})
    run_dir(s2 / "2026-12-27" / "run_d", drives["C80"][:11_000], DAY1 + 10 * H,
            ns="/bus2", custom={"driver": "bob"})
    write_bag(s2 / "2026-12-27" / "bag_e", drives["B60"], DAY1 + 12 * H, live=False)
    broken = run_dir(s2 / "broken" / "run_f", drives["B60"][:5000], DAY1 + 13 * H)
    mcap = next((broken / "graph").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-4000])              # the recorder was killed
    return root


@pytest.fixture(scope="module")
def serial(fleet) -> dict:
    return analyze_fleet([str(fleet)], group_by=("seat", "day"), backend=Backend("serial"))


def _by_name(doc: dict) -> dict[str, dict]:
    return {Path(r["run"]).name: r for r in doc["runs"]}


# -- grouping and the daily figures --------------------------------------------------------
def test_every_run_found_and_the_corrupt_one_named_and_skipped(serial, fleet):
    assert serial["counts"] == {"found": 6, "analysed": 5, "cached": 0, "read": 6,
                                "failed": 1}
    assert sorted(_by_name(serial)) == ["bag_e", "run_a", "run_b", "run_c", "run_d"]
    [bad] = serial["failed"]
    assert bad["run"] == (fleet / "seat=2" / "broken" / "run_f").as_posix()
    assert "truncated" in bad["error"] and "graph_0.mcap" in bad["error"]
    assert all(bad["run"] not in g["run_names"] for g in serial["groups"])


def test_groups_by_seat_and_day(serial):
    groups = {tuple(g["key"].values()): g["run_names"] for g in serial["groups"]}
    names = {k: sorted(Path(n).name for n in v) for k, v in groups.items()}
    assert names == {("1", "2026-12-27"): ["run_a", "run_b"], ("1", "2026-12-28"): ["run_c"],
                     ("2", "2026-12-27"): ["bag_e", "run_d"]}
    rows = _by_name(serial)
    assert rows["run_d"]["namespace"] == "/bus2" and rows["run_d"]["imu_topic"] == \
        "/bus2/seat/imu"
    assert rows["run_b"]["scenario"]["controller"] == "passive"
    assert rows["run_a"]["duration_s"] == 10.0 and rows["run_d"]["n_samples"] == 11_000


def test_group_a8_and_vdv_equal_the_hand_formula(serial):
    """A(8) = sqrt(sum a_wi^2 T_i / 28800 s), VDV = (sum VDV_i^4)^(1/4), by hand here."""
    rows = {r["run"]: r for r in serial["runs"]}
    for g in serial["groups"]:
        rs = [rows[n] for n in g["run_names"]]
        t = sum(r["duration_s"] for r in rs)
        dose2 = sum(r["aw_rms"] ** 2 * r["duration_s"] for r in rs)
        a8 = math.sqrt(dose2 / T0_S)
        vdv = sum(r["vdv"] ** 4 for r in rs) ** 0.25
        assert g["a8_m_s2"] == pytest.approx(a8, rel=1e-13)
        assert g["vdv_m_s175"] == pytest.approx(vdv, rel=1e-13)
        assert g["exposure_s"] == pytest.approx(t, rel=1e-15)
        aw_eq = math.sqrt(dose2 / t)
        assert g["time_to_a8_action_s"] == pytest.approx(T0_S * (0.5 / aw_eq) ** 2, rel=1e-12)
        assert g["time_to_a8_limit_s"] == pytest.approx(T0_S * (1.15 / aw_eq) ** 2, rel=1e-12)
        assert g["time_to_vdv_action_s"] == pytest.approx(t * (9.1 / vdv) ** 4, rel=1e-12)
        assert g["a8_action_reached"] is (a8 >= 0.5) is False     # 10-23 s of driving
        assert g["vdv_limit_reached"] is False
        for r in rs:
            assert r["partial_a8_m_s2"] == pytest.approx(
                r["aw_rms"] * math.sqrt(r["duration_s"] / T0_S), rel=1e-14)


def test_tags_from_metadata_and_directories_and_the_none_group(fleet):
    doc = analyze_fleet([str(fleet)], group_by=("driver",), backend=Backend("serial"))
    names = {g["key"]["driver"]: sorted(Path(n).name for n in g["run_names"])
             for g in doc["groups"]}
    assert names == {"anna": ["run_a", "run_b"], "bob": ["run_c", "run_d"],
                     "(none)": ["bag_e"]}                     # no tag: never dropped
    assert sum(g["runs"] for g in doc["groups"]) == doc["counts"]["analysed"] == 5


def test_day_in_another_time_zone(fleet):
    """run_b starts at 23:30 UTC on the 27th: the 28th in Berlin (UTC+1)."""
    utc = analyze_fleet([str(fleet / "seat=1")], group_by=("day",), backend=Backend("serial"))
    ber = analyze_fleet([str(fleet / "seat=1")], group_by=("day",), tz="Europe/Berlin",
                        backend=Backend("serial"))
    assert _by_name(utc)["run_b"]["group"] == {"day": "2026-12-27"}
    assert _by_name(ber)["run_b"]["group"] == {"day": "2026-12-28"}
    assert [g["runs"] for g in utc["groups"]] == [2, 1]
    assert [g["runs"] for g in ber["groups"]] == [1, 2]


def test_a_run_figure_against_an_independent_reader(serial, fleet):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(fleet / "seat=2" / "2026-12-27" / "run_d" / "graph") as r:
        conns = [x for x in r.connections if x.topic == "/bus2/seat/imu"]
        acc = np.array([ts.deserialize_cdr(raw, x.msgtype).linear_acceleration.z
                        for x, _t, raw in r.messages(connections=conns)])
    m = evaluate(acc - GRAVITY_M_S2, 1000.0)
    row = _by_name(serial)["run_d"]
    assert row["aw_rms"] == pytest.approx(m.aw_rms, rel=1e-12)
    assert row["vdv"] == pytest.approx(m.vdv, rel=1e-12)
    assert row["duration_s"] == acc.size / 1000.0
    assert row["agrees"] is True          # the live monitor's a_w, logged in the bag


def test_a_drive_split_at_its_stops_gives_the_same_day(tmp_path, drives):
    """One drive with two stops, written as one bag, and the same samples as three bags
    cut in the middle of the stops (the recorder restarted while the bus stood): the
    same A(8), daily VDV and exposure time. At each cut the seat has been still for 6 s,
    so the Wk filter, which the analysis starts afresh in each bag, has decayed (its
    slowest pole, the 0.4 Hz high-pass, by e^-10.7)."""
    still = np.zeros(12_000)
    parts = [drives["B60"], still, drives["C80"], still, drives["D50"]]
    whole = np.concatenate(parts)
    cuts = [12_000 + 6_000, 12_000 + 12_000 + 12_000 + 6_000]
    write_bag(tmp_path / "whole" / "drive", whole, DAY1, live=False)
    for i, (a, b) in enumerate(zip([0] + cuts, cuts + [whole.size])):
        write_bag(tmp_path / "split" / f"piece{i}", whole[a:b], DAY1, k0=a, live=False)
    one = analyze_fleet([str(tmp_path / "whole")], group_by=("day",),
                        backend=Backend("serial"))
    three = analyze_fleet([str(tmp_path / "split")], group_by=("day",),
                          backend=Backend("serial"))
    [g1], [g3] = one["groups"], three["groups"]
    assert g3["runs"] == 3 and g1["runs"] == 1
    assert g3["exposure_s"] == g1["exposure_s"] == whole.size / 1000.0
    assert g3["a8_m_s2"] == pytest.approx(g1["a8_m_s2"], rel=1e-9)
    assert g3["vdv_m_s175"] == pytest.approx(g1["vdv_m_s175"], rel=1e-9)
    assert g3["time_to_a8_action_s"] == pytest.approx(g1["time_to_a8_action_s"], rel=1e-9)
    # cut in the middle of the driving instead, the restarted filter costs more than that
    # (and still under a percent): the reason to cut at a stop
    write_bag(tmp_path / "mid" / "p0", whole[:6_000], DAY1, live=False)
    write_bag(tmp_path / "mid" / "p1", whole[6_000:], DAY1, k0=6_000, live=False)
    [gm] = analyze_fleet([str(tmp_path / "mid")], backend=Backend("serial"))["groups"]
    assert 1e-6 < abs(gm["a8_m_s2"] / g1["a8_m_s2"] - 1) < 1e-2


# -- the cache -------------------------------------------------------------------------------
def _copy(fleet: Path, dst: Path) -> Path:
    shutil.copytree(fleet, dst)            # copy2: sizes and mtimes kept
    return dst


def test_second_run_reads_no_bag(tmp_path, fleet, serial):
    root = _copy(fleet, tmp_path / "fleet")
    cache = tmp_path / "cache.json"
    first = analyze_fleet([str(root)], group_by=("seat", "day"), backend=Backend("serial"),
                          cache_path=cache)
    assert first["counts"]["cached"] == 0 and first["counts"]["read"] == 6
    assert len(json.loads(cache.read_text())["entries"]) == 5      # failed: not cached
    # corrupt a data chunk of run_a behind the cache's back (same size, same mtime, the
    # summary section untouched): a read would fail its CRC, so a hit proves no read
    mcap = next((root / "seat=1" / "2026-12-27" / "run_a" / "graph").glob("*.mcap"))
    st = mcap.stat()
    data = bytearray(mcap.read_bytes())
    data[4000:4048] = bytes(b ^ 0xFF for b in data[4000:4048])
    mcap.write_bytes(bytes(data))
    os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns))
    second = analyze_fleet([str(root)], group_by=("seat", "day"), backend=Backend("serial"),
                           cache_path=cache)
    assert second["counts"] == {"found": 6, "analysed": 5, "cached": 5, "read": 1,
                                "failed": 1}                # only the broken run is tried
    assert comparable(second)["groups"] == comparable(first)["groups"]
    # touched: the key changes, the run is read again, and now its corruption shows
    os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    third = analyze_fleet([str(root)], group_by=("seat", "day"), backend=Backend("serial"),
                          cache_path=cache)
    assert third["counts"]["cached"] == 4 and third["counts"]["read"] == 2
    assert sorted(Path(f["run"]).name for f in third["failed"]) == ["run_a", "run_f"]
    assert "CRC" in next(f["error"] for f in third["failed"] if "run_a" in f["run"])


def test_a_changed_bag_is_read_again(tmp_path, fleet, drives):
    root = _copy(fleet, tmp_path / "fleet")
    cache = tmp_path / "cache.json"
    first = analyze_fleet([str(root)], backend=Backend("serial"), cache_path=cache)
    bag = root / "seat=2" / "2026-12-27" / "bag_e"
    shutil.rmtree(bag)
    write_bag(bag, 2.0 * drives["B60"], DAY1 + 12 * H, live=False)   # a rougher drive
    again = analyze_fleet([str(root)], backend=Backend("serial"), cache_path=cache)
    assert again["counts"]["cached"] == 4 and again["counts"]["read"] == 2
    assert _by_name(again)["bag_e"]["aw_rms"] == pytest.approx(
        2.0 * _by_name(first)["bag_e"]["aw_rms"], rel=1e-9)
    assert _by_name(again)["run_a"] == _by_name(first)["run_a"]


def test_cache_invalidated_by_options_and_code_version(tmp_path, fleet, serial):
    cache = tmp_path / "cache.json"
    base = FleetOptions()
    analyze_fleet([str(fleet)], options=base, backend=Backend("serial"), cache_path=cache)
    same = analyze_fleet([str(fleet)], options=base, backend=Backend("serial"),
                         cache_path=cache)
    assert same["counts"]["cached"] == 5
    g = analyze_fleet([str(fleet)], options=FleetOptions(gravity_m_s2=9.81),
                      backend=Backend("serial"), cache_path=cache)
    assert g["counts"]["cached"] == 0
    assert _by_name(g)["run_a"]["aw_rms"] != _by_name(same)["run_a"]["aw_rms"]
    fs = analyze_fleet([str(fleet)], options=FleetOptions(fs_hz=1000.0),
                       backend=Backend("serial"), cache_path=cache)
    assert fs["counts"]["cached"] == 0
    code = analyze_fleet([str(fleet)], options=FleetOptions(code_version="another build"),
                         backend=Backend("serial"), cache_path=cache)
    assert code["counts"]["cached"] == 0
    assert code["method"]["code_version"] == "another build"
    remap = analyze_fleet([str(fleet / "seat=1")],
                          options=FleetOptions(remap=(("imu", "/seat/imu"),)),
                          backend=Backend("serial"), cache_path=cache)
    assert remap["counts"]["cached"] == 0


def test_cached_summaries_equal_fresh_ones(tmp_path, fleet, serial):
    cache = tmp_path / "cache.json"
    analyze_fleet([str(fleet)], group_by=("seat", "day"), backend=Backend("serial"),
                  cache_path=cache)
    hit = analyze_fleet([str(fleet)], group_by=("seat", "day"), backend=Backend("serial"),
                        cache_path=cache)
    assert hit["counts"]["cached"] == 5
    assert comparable(hit) == comparable(serial)           # JSON round trip: exact floats


# -- the command -----------------------------------------------------------------------------
def test_cli_fleet_outputs_and_exit_code(tmp_path, fleet, capsys):
    out = tmp_path / "out"
    code = cli_main(["analyze", str(fleet), "--out", str(out), "--group-by", "seat,day",
                     "--jobs", "1", "--quiet"])
    o, e = capsys.readouterr()
    assert code == 3                                       # some runs failed, rest written
    failed = [ln for ln in e.splitlines() if ln.startswith("FAILED")]
    assert len(failed) == 1 and "run_f" in failed[0] and "truncated" in failed[0]
    assert "fleet: 6 runs, 5 analysed (0 from the cache, 6 read), 1 failed" in o
    assert "seat=1, day=2026-12-27: 2 runs" in o
    for name in ("fleet.json", "fleet_runs.csv", "fleet_groups.csv", "fleet_report.md",
                 "fleet_exposure.png", "fleet_cache.json"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "fleet.json").read_text())
    assert [g["key"] for g in doc["groups"]] == [g["key"] for g in
                                                 analyze_fleet([str(fleet)],
                                                               group_by=("seat", "day"),
                                                               backend=Backend("serial"))
                                                 ["groups"]]
    csv_rows = (out / "fleet_runs.csv").read_text().splitlines()
    assert csv_rows[0].startswith("run,status,seat,day,start_utc,duration_s")
    assert sum(",failed," in r for r in csv_rows) == 1 and len(csv_rows) == 7
    md = (out / "fleet_report.md").read_text()
    assert "## Failed runs (skipped)" in md and "run_f" in md
    # again: every good run from the cache
    code = cli_main(["analyze", str(fleet), "--out", str(out), "--group-by", "seat,day",
                     "--jobs", "1", "--quiet", "--no-figures"])
    o, _e = capsys.readouterr()
    assert code == 3 and "(5 from the cache, 1 read)" in o


def test_cli_glob_all_good_exits_zero(tmp_path, fleet, capsys):
    code = cli_main(["analyze", f"{fleet}/seat=1/*", "--out", str(tmp_path / "o"),
                     "--jobs", "1", "--quiet", "--no-cache"])
    o, _e = capsys.readouterr()
    assert code == 0 and "fleet: 3 runs, 3 analysed" in o
    assert not (tmp_path / "o" / "fleet_cache.json").exists()


@pytest.mark.parametrize("args, words", [
    (["{fleet}/nothing*"], ["matches nothing"]),
    (["{fleet}", "--group-by", "seat,,day"], ["--group-by", "is not a key"]),
    (["{fleet}", "--tz", "Mars/Olympus"], ["--tz", "not a time zone"]),
    (["{fleet}", "--jobs", "0"], ["--jobs must be at least 1"]),
    (["{fleet}", "--jobs", "2", "--scheduler", "tcp://h:1"], ["exclude each other"]),
    (["{fleet}/seat=2/broken"], ["none of the 1 runs"]),
])
def test_cli_fleet_bad_input_is_one_error_line(tmp_path, fleet, capsys, args, words):
    argv = [a.replace("{fleet}", str(fleet)) for a in args]
    code = cli_main(["analyze", *argv, "--out", str(tmp_path / "o"), "--quiet"])
    _o, e = capsys.readouterr()
    errors = [ln for ln in e.splitlines() if ln.startswith("ERROR:")]
    assert code == 2 and len(errors) == 1, e
    for w in words:
        assert w in errors[0]


def test_summarize_run_is_what_a_job_returns(fleet, serial):
    """The job's value is plain data (it crosses the network) and is the row's numbers."""
    from seat_analysis.fleet_run import RunJob
    path = fleet / "seat=1" / "2026-12-27" / "run_a"
    s = summarize_run(RunJob(str(path), FleetOptions(code_version="x")))
    assert json.loads(json.dumps(s)) == s
    row = _by_name(serial)["run_a"]
    assert {k: row[k] for k in s} == s


# -- on a real Dask cluster (2 worker processes) ----------------------------------------------
def kill_worker_once(job, *, marker: str, log: str, victim: str) -> dict:
    """SIGKILLs its own worker the first time it is given ``victim``; logs completions."""
    if Path(job.path).name == victim and first_time(marker):
        os.kill(os.getpid(), signal.SIGKILL)
    value = summarize_run(job)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(Path(job.path).name + "\n")
    return value


@pytest.fixture(scope="module")
def client():
    """One LocalCluster of 2 worker processes for the module (what ``--jobs 2`` makes)."""
    with local_cluster() as cl:
        yield cl


@pytest.mark.slow
def test_local_cluster_gives_the_serial_results(client, fleet, serial):
    dist = analyze_fleet([str(fleet)], group_by=("seat", "day"),
                         backend=Backend("local", workers=2), client=client)
    assert comparable(dist) == comparable(serial)
    assert dist["counts"] == serial["counts"]
    assert len(client.scheduler_info()["workers"]) == 2


@pytest.mark.slow
def test_worker_killed_mid_run_is_retried_and_counted_once(client, fleet, serial, tmp_path):
    marker, log = str(tmp_path / "killed"), str(tmp_path / "done.log")
    job = functools.partial(kill_worker_once, marker=marker, log=log, victim="run_c")
    dist = analyze_fleet([str(fleet)], group_by=("seat", "day"),
                         backend=Backend("local", workers=2), client=client, job_fn=job)
    assert Path(marker).exists()                           # a worker really died in run_c
    assert comparable(dist) == comparable(serial)          # one result per run, same totals
    assert len(dist["runs"]) == 5 and dist["counts"]["analysed"] == 5
    assert sum(g["exposure_s"] for g in dist["groups"]) == \
        sum(g["exposure_s"] for g in serial["groups"])
    done = Path(log).read_text().split()
    assert done.count("run_c") == 1                        # the killed attempt never finished
    assert set(done) >= {"run_a", "run_b", "run_c", "run_d", "bag_e"}
