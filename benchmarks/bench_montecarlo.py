"""Benchmark: Monte Carlo scenarios per second, serial against a local Dask cluster.

One run measures both on the same draw (``seatstack study --monte-carlo``'s engine:
:func:`seat_study.montecarlo_run.run_monte_carlo`): N scenarios, each driven under the
default controllers (passive, skyhook, pid, lqr), 250 m as the study. Both sides are warmed
first (imports, numba caches: one scenario in this process, one per worker), so the figures
are the steady rate; the cluster's start-up is printed apart, and the end-to-end time of a
cold ``--jobs N`` run beside it. The two runs' results must be identical (checked).

Also prints what crosses the network per job: the pickled job and its pickled result.

    .venv/bin/python benchmarks/bench_montecarlo.py [--n 40] [--jobs 2] [--distance 250]
"""
from __future__ import annotations

import argparse
import logging
import pickle
import sys
import time

from seat_study.parallel import Backend
from seat_study.montecarlo import draw_scenarios
from seat_study.montecarlo_job import DEFAULT_MC_CONTROLLERS, McJob, run_job
from seat_study.montecarlo_run import run_monte_carlo


def _warm(_=None) -> int:
    """One short scenario: imports, the numba caches and the designs of this process."""
    d = draw_scenarios(1, seed=123)[0]
    run_job(McJob(d, DEFAULT_MC_CONTROLLERS, None, 1.0))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=40, help="scenarios [40]")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes [2]")
    ap.add_argument("--distance", type=float, default=250.0, help="m per drive [250]")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    kw = dict(controllers=DEFAULT_MC_CONTROLLERS, distance_m=a.distance)

    _warm()
    t = time.perf_counter()
    serial = run_monte_carlo(a.n, a.seed, **kw)
    t_serial = time.perf_counter() - t

    from distributed import Client, LocalCluster
    t = time.perf_counter()
    cluster = LocalCluster(n_workers=a.jobs, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    t_start = time.perf_counter() - t
    t = time.perf_counter()
    client.run(_warm)                       # every worker, once
    t_warm = time.perf_counter() - t
    try:
        t = time.perf_counter()
        dist = run_monte_carlo(a.n, a.seed, backend=Backend("local", workers=a.jobs),
                               client=client, **kw)
        t_dist = time.perf_counter() - t
    finally:
        client.close()
        cluster.close()
    if dist.rows != serial.rows:
        print("ERROR: the cluster's results differ from the serial run's", file=sys.stderr)
        return 1

    ctrls = tuple(kw["controllers"])
    job = McJob(serial.draws[0], ctrls, a.distance)
    n_steps = sum(round(a.distance / (d.speed_kmh / 3.6) * 1000) for d in serial.draws)
    print(f"{a.n} scenarios x {len(ctrls)} controllers, {a.distance:g} m each "
          f"({n_steps * len(ctrls) / 1e6:.2f} M plant steps in all)")
    print(f"serial                : {t_serial:7.2f} s  {a.n / t_serial:6.2f} scenarios/s  "
          f"({t_serial / a.n * 1e3:.0f} ms per scenario)")
    print(f"local, {a.jobs} workers (warm): {t_dist:7.2f} s  {a.n / t_dist:6.2f} scenarios/s")
    print(f"cluster start-up      : {t_start:7.2f} s, worker warm-up {t_warm:.2f} s")
    cold = t_start + t_warm + t_dist
    print(f"speed-up (warm)       : {t_serial / t_dist:7.2f} x   (ideal {a.jobs} x)")
    print(f"speed-up (cold, with start-up and warm-up): {t_serial / cold:.2f} x")
    print(f"per job over the network: {len(pickle.dumps(job))} B in, "
          f"{len(pickle.dumps(serial.jobs[0].value))} B out (pickled)")
    print("results identical to the serial run: yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
