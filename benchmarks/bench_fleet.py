"""Benchmark: fleet analysis throughput, serial vs local-parallel, in one run.

Builds a fleet (or takes ``--fleet DIR``): ``--runs`` run directories of ``--seconds`` s
each, a 1 kHz accelerometer and the live monitor's a_w RMS written with the project's
BagWriter from real ``rclpy.serialization.serialize_message`` messages (the seat
acceleration of an offline-engine drive, a different road per run). Then, alternating the
two in each repeat so that a drift of the machine's load hits both alike, it times
``analyze_fleet`` with no cache:

* serial: every run in this process (``--jobs 1``);
* local: a ``dask.distributed`` LocalCluster of ``--jobs`` worker processes, started and
  stopped inside the timing (what ``seatstack analyze --jobs N`` costs a user), and the
  same on an already-running cluster (the jobs alone).

Prints, per mode, the throughput in hours of drive analysed per minute of wall time
(median, min, max over ``--repeat``), the wall-time percentiles, and the ratios. Every mode
must give the serial results exactly (checked; the run fails otherwise).

    .venv/bin/python benchmarks/bench_fleet.py [--runs 16] [--seconds 120] [--jobs 2]
                                               [--repeat 3] [--fleet DIR]
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def build_fleet(root: Path, runs: int, seconds: float) -> Path:
    """``runs`` run directories under ``root`` (seat=<i % 4>/run_<i>)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_fleet import DAY1, H, run_dir            # the tests' real-message writer

    from seat_study.engine import Scenario, run_scenario
    roads = ("A", "B", "C", "D")
    for i in range(runs):
        road = roads[i % len(roads)]
        r = run_scenario(Scenario(road_class=road, speed_kmh=40.0 + 10 * (i % 5),
                                  duration_s=seconds, distance_m=None, controller="lqr",
                                  seed=i))
        run_dir(root / f"seat={i % 4}" / f"run_{i:03d}", np.asarray(r.trajectory.accel),
                DAY1 + (i % 12) * H, road=road)
    return root


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16, help="runs in the built fleet [16]")
    ap.add_argument("--seconds", type=float, default=120.0, help="drive per run [s] [120]")
    ap.add_argument("--jobs", type=int, default=2, help="local worker processes [2]")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of each mode [3]")
    ap.add_argument("--fleet", default=None, metavar="DIR", help="analyse this fleet instead")
    a = ap.parse_args()

    from distributed import Client, LocalCluster

    from seat_analysis.fleet import analyze_fleet, comparable
    from seat_study.parallel import Backend

    tmp = None
    if a.fleet is None:
        tmp = Path(tempfile.mkdtemp(prefix="bench_fleet_"))
        t = time.perf_counter()
        fleet = build_fleet(tmp / "fleet", a.runs, a.seconds)
        print(f"built {a.runs} runs of {a.seconds:g} s in {time.perf_counter() - t:.1f} s "
              f"({fleet})")
    else:
        fleet = Path(a.fleet)
    try:
        def run(backend, client=None):
            t = time.perf_counter()
            doc = analyze_fleet([str(fleet)], backend=backend, client=client)
            return time.perf_counter() - t, doc

        ref_t, ref = run(Backend("serial"))          # warm-up: imports, page cache
        hours = ref["drive_s"] / 3600.0
        print(f"fleet: {ref['counts']['analysed']} runs, {hours:.3f} h of drive, "
              f"{sum(r['bytes'] for r in ref['runs']) / 1e6:.0f} MB; warm-up serial "
              f"{ref_t:.2f} s")
        times: dict[str, list[float]] = {"serial": [], f"local x{a.jobs} (with start-up)": [],
                                         f"local x{a.jobs} (running cluster)": []}
        cluster = LocalCluster(n_workers=a.jobs, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0")
        client = Client(cluster)
        try:
            run(Backend("local", workers=a.jobs), client)           # warm the workers
            for _ in range(a.repeat):
                for mode in times:
                    if mode == "serial":
                        dt, doc = run(Backend("serial"))
                    elif "start-up" in mode:
                        dt, doc = run(Backend("local", workers=a.jobs))
                    else:
                        dt, doc = run(Backend("local", workers=a.jobs), client)
                    if comparable(doc) != comparable(ref):
                        print(f"ERROR: {mode} gave other results than serial", file=sys.stderr)
                        return 1
                    times[mode].append(dt)
        finally:
            client.close()
            cluster.close()
        print(f"\n{'mode':<34}{'h/min med':>10}{'min':>8}{'max':>8}"
              f"{'wall s p50':>12}{'p90':>8}{'max':>8}")
        med = {}
        for mode, ts in times.items():
            rates = [hours / (t / 60.0) for t in ts]
            med[mode] = statistics.median(rates)
            print(f"{mode:<34}{med[mode]:>10.2f}{min(rates):>8.2f}{max(rates):>8.2f}"
                  f"{_pct(ts, 50):>12.2f}{_pct(ts, 90):>8.2f}{max(ts):>8.2f}")
        base = med["serial"]
        for mode in list(times)[1:]:
            print(f"  {mode} / serial: {med[mode] / base:.2f}x")
        print(f"  (results identical to serial in every repeat; {a.repeat} repeats, "
              "modes alternated)")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
