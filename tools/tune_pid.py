#!/usr/bin/env python3
"""Tune the PID seat controller (seat_control/seat_control/pid.py) on the paper's scenarios.

Run (about 2 minutes on the 2-core dev box; one core)::

    .venv/bin/python tools/tune_pid.py                 # tune, then print the tables
    .venv/bin/python tools/tune_pid.py --report-only   # the tables for pid.py's defaults

Objective: the mean ISO 2631-1 a_w (Wk-weighted RMS, the metric of
:func:`seat_control.comfort.metrics.evaluate`) over the paper's 14 (road class, speed)
scenarios (:data:`seat_study.engine.PAPER_SCENARIOS`), each a short drive of
``--distance-m`` (default 100 m, not the study's 250 m, to keep one evaluation near 25 ms)
on road seed(s) ``--seeds`` (default 0), from the static equilibrium on the road's first
sample. Penalties, added to the objective at 10 per unit of the worst relative violation (so
a feasible point always wins):

* peak stroke ``max |z1 - z2|`` over every drive <= ``--stroke-max-m`` (default 0.05 m, the
  paper's y_max and the stroke guard's end stop);
* saturation share (the fraction of steps with ``|u| = 1``) in every drive <=
  ``--sat-share-max`` (default 0.10: no more than the paper's printed gain ``lqr-paper``
  saturates on these drives, 9.6 % on D60 at 100 m, seed 0; the paper accepts saturation on
  the D road, Fig. 11. The default ``lqr`` reaches 2.5 % there);
* robustness of the linear loop (no saturation, no guard): peak sensitivity
  ``Ms = max |1 / (1 + L)|`` <= ``--ms-max`` (default 2.0, i.e. a modulus margin of 0.5,
  which guarantees a gain margin >= 2 (6 dB) and a phase margin >= 29 deg), and the discrete
  closed loop must be stable. L is the loop at the command: the plant's u -> z1dot (the exact
  ZOH model at 1 ms) times the PID's z1dot -> u. Without it the optimiser buys comfort with
  ever larger gains on a loop that only the model's ideal actuator keeps stable.

Search: :func:`scipy.optimize.differential_evolution` (fixed ``--de-seed``) over
Kp [N s/m], Ki [N/m], Kd [kg] and the integrator leak [s] within :data:`BOUNDS`, the
derivative filter held at pid.DEFAULT_DERIV_FILTER_S; then a bounded Nelder-Mead polish.
The simulation is :func:`seat_control.pid.simulate_pid` (the compiled loop of the law's own
:func:`~seat_control.pid.pid_step`), and a_w is computed with the Wk sections of
``evaluate`` (designed once; the script checks that the two agree on the final gains).

Output: progress per generation, the tuned gains as pid.py constants, the loop's margins,
and the a_w per scenario against the passive seat and the LQR (``make_controller("lqr")``,
and the printed gain ``lqr-paper``) on the tuning drives and on the study's 250 m drives
(seed 0; and the mean over ``--check-seeds``, out of sample), and a robustness check: B100
and D60 with the seat worn, the driver 40 kg lighter or heavier, or the actuator twice as
slow, every law kept at its nominal design. docs/controllers.md (PID) holds the summary of
one run.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

import numpy as np
from scipy import optimize, signal

from seat_control.closed_loop import simulate
from seat_control.comfort.metrics import evaluate
from seat_control.comfort.weighting import design_wk
from seat_control.controllers import level_for, make_controller
from seat_control.level import DEFAULT_LEVEL_CORNER_HZ
from seat_control.pid import (DEFAULT_DERIV_FILTER_S, DEFAULT_GAINS, PidGains, make_pid,
                              simulate_pid)
from seat_sim.discrete import discretize
from seat_sim.model import Z1D, equilibrium_state
from seat_sim.params import TABLE1
from seat_study.engine import PAPER_SCENARIOS, Scenario, road_samples

#: Search box: Kp [N s/m], Ki [N/m], Kd [kg], leak_s [s].
BOUNDS = ((0.0, 10000.0), (0.0, 200000.0), (0.0, 2000.0), (0.02, 5.0))
PENALTY = 10.0
FS_HZ = 1000.0
DT_S = 1e-3


def roads(distance_m: float, seeds) -> list[tuple[str, float, int, np.ndarray]]:
    """(class, speed, seed, road samples) of every paper scenario and seed."""
    out = []
    for seed in seeds:
        for cls, v in PAPER_SCENARIOS:
            sc = Scenario(road_class=cls, speed_kmh=v, seed=seed, controller="passive",
                          distance_m=distance_m)
            out.append((cls, v, seed, np.asarray(road_samples(sc))))
    return out


class Drives:
    """The drives of one evaluation set, and the per-drive figures of a law on them."""

    def __init__(self, drives, model):
        self.drives = drives
        self.model = model
        self.sos = design_wk(FS_HZ).sos

    def aw(self, accel: np.ndarray) -> float:
        return float(np.sqrt(np.mean(signal.sosfilt(self.sos, accel) ** 2)))

    def run(self, law) -> np.ndarray:
        """(n_drives, 3): a_w [m/s^2], peak stroke [m], saturation share [-]."""
        res = np.empty((len(self.drives), 3))
        for i, (_, _, _, z) in enumerate(self.drives):
            x0 = equilibrium_state(z[0])
            if getattr(law, "name", "") == "pid":
                tr = simulate_pid(self.model, law, z, x0)
            else:
                tr = simulate(self.model, law, z, x0)
            if not np.all(np.isfinite(tr.accel)):
                res[i] = (np.inf, np.inf, 1.0)
                continue
            res[i] = (self.aw(tr.accel), np.max(np.abs(tr.x[:, 0] - tr.x[:, 2])),
                      np.mean(np.abs(tr.u) >= 1.0))
        return res


class LoopMargins:
    """Linear loop of the PID on the discrete plant (saturation and stroke guard off).

    The PID reads only z1dot, so the loop is SISO: P(z) = e_z1dot' (zI - Ad)^-1 Bd (command
    to seat velocity), C(z) the PID from z1dot to u (the formula of pid.py's pid_step, in z),
    and L = -C P. ``Ms`` is max |1/(1 + L)| on a log grid of 0.01-499 Hz; ``gm`` the gain
    margin (smallest 1/|L| where L crosses the negative real axis), ``pm_deg`` the phase
    margin (where |L| = 1); ``rho`` the spectral radius of the closed loop (< 1: stable).
    """

    def __init__(self, model, n: int = 4000):
        self.model = model
        self.f_hz = np.logspace(-2, math.log10(0.499 / model.dt_s), n)
        self.z = np.exp(1j * 2 * np.pi * self.f_hz * model.dt_s)
        eye = np.eye(7)
        c = eye[Z1D]
        self.P = np.array([c @ np.linalg.solve(zk * eye - model.Ad, model.Bd) for zk in self.z])

    def loop(self, g: PidGains, ka: float = TABLE1.ka) -> np.ndarray:
        dt = self.model.dt_s
        lam = math.exp(-dt / g.leak_s)
        al = math.exp(-dt / g.deriv_filter_s) if g.deriv_filter_s > 0 else 0.0
        zi = 1.0 / self.z
        # F = Kp e + Ki dt z^-1/(1 - lam z^-1) e + Kd (1 - al)(1 - z^-1)/(dt (1 - al z^-1)) e,
        # e = -z1dot, u = F / ka: so u = -Cpid z1dot and L = Cpid P
        cpid = (g.kp_n_s_per_m + g.ki_n_per_m * dt * zi / (1.0 - lam * zi)
                + g.kd_kg * (1.0 - al) * (1.0 - zi) / (dt * (1.0 - al * zi))) / ka
        return cpid * self.P

    def rho(self, g: PidGains, ka: float = TABLE1.ka) -> float:
        m, dt = self.model, self.model.dt_s
        lam = math.exp(-dt / g.leak_s)
        al = math.exp(-dt / g.deriv_filter_s) if g.deriv_filter_s > 0 else 0.0
        kp, ki, kd = g.kp_n_s_per_m, g.ki_n_per_m, g.kd_kg
        e1 = np.eye(7)[Z1D]
        # state (x, I[k], D[k-1], e[k-1]) of pid_step, e = -z1dot
        A = np.zeros((10, 10))
        A[:7, :7] = m.Ad + np.outer(m.Bd, -(kp + kd * (1 - al) / dt) * e1 / ka)
        A[:7, 7] = m.Bd * ki / ka
        A[:7, 8] = m.Bd * kd * al / ka
        A[:7, 9] = -m.Bd * kd * (1 - al) / dt / ka
        A[7, :7], A[7, 7] = -dt * e1, lam
        A[8, :7], A[8, 8], A[8, 9] = -(1 - al) / dt * e1, al, -(1 - al) / dt
        A[9, :7] = -e1
        return float(np.max(np.abs(np.linalg.eigvals(A))))

    def margins(self, g: PidGains) -> dict:
        L = self.loop(g)
        ms = float(np.max(1.0 / np.abs(1.0 + L)))
        ph = np.angle(L)
        cross = np.nonzero((np.abs(np.diff(np.sign(L.imag))) > 0) & (L.real[1:] < 0))[0]
        gm = float(np.min(1.0 / np.abs(L[cross + 1]))) if cross.size else math.inf
        mag = np.abs(L)
        up = np.nonzero(np.diff(np.sign(mag - 1.0)) != 0)[0]
        pm = float(np.min(180.0 - np.abs(np.degrees(ph[up + 1])))) if up.size else math.inf
        return {"Ms": ms, "gm": gm, "pm_deg": pm, "rho": self.rho(g)}


def gains_of(theta) -> PidGains:
    kp, ki, kd, leak = (float(v) for v in theta)
    return PidGains(kp, ki, kd, leak, DEFAULT_DERIV_FILTER_S)


def cost(res: np.ndarray, margins: dict, args) -> float:
    if not np.all(np.isfinite(res)) or not margins["rho"] < 1.0:
        return 1e6
    over_stroke = max(0.0, float(res[:, 1].max()) / args.stroke_max_m - 1.0)
    over_sat = max(0.0, float(res[:, 2].max()) / args.sat_share_max - 1.0)
    over_ms = max(0.0, margins["Ms"] / args.ms_max - 1.0)
    return float(res[:, 0].mean()) + PENALTY * (over_stroke + over_sat + over_ms)


def tune(args, drives: Drives, loops: LoopMargins) -> PidGains:
    n_eval = [0]
    best = [math.inf, None]

    def objective(theta):
        g = gains_of(theta)
        mg = loops.margins(g)
        j = 1e6 if not mg["rho"] < 1.0 else cost(drives.run(make_pid(TABLE1, g, level=args.level)),
                                                      mg, args)
        n_eval[0] += 1
        if j < best[0]:
            best[:] = [j, np.array(theta, dtype=float)]
        return j

    t0 = time.perf_counter()
    gen = [0]

    def progress(xk, convergence=0.0):
        gen[0] += 1
        g = gains_of(best[1])
        print(f"  gen {gen[0]:3d}  evals {n_eval[0]:5d}  {time.perf_counter() - t0:5.0f} s  "
              f"best J {best[0]:.5f}  Kp {g.kp_n_s_per_m:7.1f} Ki {g.ki_n_per_m:8.1f} "
              f"Kd {g.kd_kg:7.2f} leak {g.leak_s:5.3f}  conv {convergence:.3f}", flush=True)

    if args.polish_only:
        x0 = np.array([DEFAULT_GAINS.kp_n_s_per_m, DEFAULT_GAINS.ki_n_per_m,
                       DEFAULT_GAINS.kd_kg, DEFAULT_GAINS.leak_s])
        de = optimize.OptimizeResult(x=x0, fun=objective(x0))
        print(f"polish only, from pid.py's gains: J {de.fun:.5f}", flush=True)
    else:
        print(f"differential evolution: popsize {args.popsize} x {len(BOUNDS)} parameters, "
              f"maxiter {args.maxiter}, seed {args.de_seed}", flush=True)
        de = optimize.differential_evolution(
            objective, BOUNDS, seed=args.de_seed, popsize=args.popsize, maxiter=args.maxiter,
            tol=1e-4, polish=False, init="sobol", callback=progress)
        print(f"DE: J {de.fun:.5f} after {de.nfev} evaluations ({de.message})", flush=True)
    nm = optimize.minimize(objective, de.x, method="Nelder-Mead", bounds=BOUNDS,
                           options={"xatol": 1e-3, "fatol": 1e-6, "maxfev": args.polish_evals,
                                    "initial_simplex": _simplex(de.x)})
    print(f"Nelder-Mead polish: J {nm.fun:.5f} after {nm.nfev} evaluations "
          f"({time.perf_counter() - t0:.0f} s in all)", flush=True)
    return gains_of(nm.x if nm.fun <= de.fun else de.x)


def _simplex(x0) -> np.ndarray:
    """A starting simplex of 5 % of each bound's span from x0 (inward at an upper bound)."""
    x0 = np.asarray(x0, dtype=float)
    pts = [x0]
    for i, (lo, hi) in enumerate(BOUNDS):
        p = x0.copy()
        step = 0.05 * (hi - lo)
        p[i] = p[i] + step if p[i] + step <= hi else p[i] - step
        pts.append(p)
    return np.array(pts)


def table(title: str, drives: Drives, laws: dict[str, object]) -> dict[str, np.ndarray]:
    res = {name: drives.run(law) for name, law in laws.items()}
    print(f"\n{title}")
    names = list(laws)
    print("class  km/h  " + "  ".join(f"{n:>9s}" for n in names)
          + "   pid/passive  pid/lqr   pid stroke [m]  pid sat.")
    for i, (cls, v, seed, _) in enumerate(drives.drives):
        print(f"  {cls}   {v:4.0f}  " + "  ".join(f"{res[n][i, 0]:9.4f}" for n in names)
              + f"   {res['pid'][i, 0] / res['passive'][i, 0] - 1:+10.1%}"
              f"  {res['pid'][i, 0] / res['lqr'][i, 0] - 1:+7.1%}"
              f"   {res['pid'][i, 1]:12.4f}  {res['pid'][i, 2]:7.2%}")
    print("  mean       " + "  ".join(f"{res[n][:, 0].mean():9.4f}" for n in names)
          + f"   {res['pid'][:, 0].mean() / res['passive'][:, 0].mean() - 1:+10.1%}"
          f"  {res['pid'][:, 0].mean() / res['lqr'][:, 0].mean() - 1:+7.1%}")
    for n in names:
        print(f"  {n:9s}: peak stroke {res[n][:, 1].max():.4f} m, largest saturation share "
              f"{res[n][:, 2].max():.2%}, mean a_w {res[n][:, 0].mean():.4f} m/s^2")
    return res


def seed_list(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--distance-m", type=float, default=100.0, help="tuning drive length [m]")
    ap.add_argument("--seeds", type=seed_list, default=[0],
                    help="tuning road seeds, e.g. 0 or 0-2")
    ap.add_argument("--check-seeds", type=seed_list, default=seed_list("1-5"),
                    help="out-of-sample road seeds for the 250 m check")
    ap.add_argument("--stroke-max-m", type=float, default=0.05)
    ap.add_argument("--sat-share-max", type=float, default=0.10)
    ap.add_argument("--ms-max", type=float, default=2.0)
    ap.add_argument("--popsize", type=int, default=15)
    ap.add_argument("--maxiter", type=int, default=100)
    ap.add_argument("--polish-evals", type=int, default=150)
    ap.add_argument("--de-seed", type=int, default=1)
    ap.add_argument("--report-only", action="store_true",
                    help="skip the search; report pid.py's default gains")
    ap.add_argument("--polish-only", action="store_true",
                    help="skip the evolution: polish pid.py's default gains (Nelder-Mead)")
    ap.add_argument("--level-corner", type=float, default=DEFAULT_LEVEL_CORNER_HZ,
                    help="the road-level reference's corner [Hz] that the PID is tuned on "
                         "(default: the product's, %(default)s Hz; 0 = absolute heights)")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.level_corner) and args.level_corner >= 0):
        ap.error(f"--level-corner must be a finite number >= 0 Hz, got {args.level_corner}")
    args.level = level_for("pid", args.level_corner)

    model = discretize(TABLE1, DT_S)
    loops = LoopMargins(model)
    tuning = Drives(roads(args.distance_m, args.seeds), model)
    print(f"tuning set: {len(tuning.drives)} drives of {args.distance_m:g} m "
          f"(seeds {args.seeds}), {sum(len(d[3]) for d in tuning.drives)} steps per evaluation")
    gains = DEFAULT_GAINS if args.report_only else tune(args, tuning, loops)
    gains = PidGains(*(float(f"{v:.6g}") for v in gains))   # as printed for pid.py

    print("\ngains (seat_control/seat_control/pid.py):")
    print(f"DEFAULT_KP_N_S_PER_M = {gains.kp_n_s_per_m!r}")
    print(f"DEFAULT_KI_N_PER_M = {gains.ki_n_per_m!r}")
    print(f"DEFAULT_KD_KG = {gains.kd_kg!r}")
    print(f"DEFAULT_LEAK_S = {gains.leak_s!r}")
    print(f"DEFAULT_DERIV_FILTER_S = {gains.deriv_filter_s!r}")
    mg = loops.margins(gains)
    print(f"linear loop: Ms {mg['Ms']:.3f}, gain margin {mg['gm']:.2f} "
          f"({20 * math.log10(mg['gm']):.1f} dB), phase margin {mg['pm_deg']:.1f} deg, "
          f"closed-loop spectral radius {mg['rho']:.6f}")

    pid = make_pid(TABLE1, gains, level=args.level)
    laws = {"passive": make_controller("passive"), "lqr": make_controller("lqr"),
            "lqr-paper": make_controller("lqr-paper"), "pid": pid}
    j = cost(tuning.run(pid), mg, args)
    table(f"a_w [m/s^2] on the tuning drives ({args.distance_m:g} m, seeds {args.seeds}); "
          f"J = {j:.5f}", tuning, laws)
    _, _, _, z = tuning.drives[0]     # the script's a_w is evaluate()'s: check on one drive
    tr = simulate_pid(model, pid, z, equilibrium_state(z[0]))
    diff = abs(evaluate(tr.accel, FS_HZ).aw_rms - tuning.aw(tr.accel))
    print(f"  check: |a_w(evaluate) - a_w(script)| = {diff:.1e} m/s^2")

    table("a_w [m/s^2] on the study's drives (250 m, seed 0)",
          Drives(roads(250.0, [0]), model), laws)
    check = Drives(roads(250.0, args.check_seeds), model)
    res = {n: check.run(law) for n, law in laws.items()}
    print(f"\nout of sample: 250 m, seeds {args.check_seeds} ({len(check.drives)} drives)")
    for n in laws:
        red = 1.0 - res[n][:, 0] / res["passive"][:, 0]
        print(f"  {n:9s}: mean a_w {res[n][:, 0].mean():.4f} m/s^2, reduction vs passive "
              f"mean {red.mean():5.1%} (min {red.min():5.1%}), peak stroke "
              f"{res[n][:, 1].max():.4f} m, largest saturation share {res[n][:, 2].max():.2%}")
    robustness(laws)
    return 0


#: Plant variants of the robustness check (the laws keep their nominal design).
VARIANTS = (("nominal", {}), ("seat wear 50 %", {"k1": 10000.0, "c1": 500.0}),
            ("driver -40 kg", {"m1": 60.0}), ("driver +40 kg", {"m1": 140.0}),
            ("actuator lag x2", {"Ta": 0.06}))


def robustness(laws) -> None:
    """a_w on B100 and D60 (250 m, seed 0) with the plant changed and the laws as designed for
    the nominal plant (paper section 3.4; the PID uses no model but ka), and the PID loop's
    Ms on each plant."""
    print("\nrobustness: plant changed, laws designed on Table 1 (250 m, seed 0); a_w [m/s^2] "
          "(peak stroke [m])")
    drives = [d for d in roads(250.0, [0]) if (d[0], d[1]) in (("B", 100), ("D", 60))]
    print(f"  {'plant':16s} {'class':>5s} " + " ".join(f"{n:>17s}" for n in laws) + "  pid Ms")
    for label, change in VARIANTS:
        plant = replace(TABLE1, **change)
        m = discretize(plant, DT_S)
        res = {n: Drives(drives, m).run(law) for n, law in laws.items()}
        ms = LoopMargins(m, n=1000).margins(laws["pid"].gains)["Ms"]
        for i, (cls, v, _, _) in enumerate(drives):
            print(f"  {label:16s} {cls}{v:<4.0f} " + " ".join(
                f"{res[n][i, 0]:8.4f} ({res[n][i, 1]:.4f})" for n in laws)
                + (f"  {ms:.3f}" if i == 0 else ""))


if __name__ == "__main__":
    sys.exit(main())
