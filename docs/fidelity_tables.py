#!/usr/bin/env python3
"""Print the tables of docs/fidelity.md: our numbers beside every number the paper reports.

Regenerate everything (about 5 minutes on the 2-core dev box)::

    .venv/bin/seatstack study --out out/fidelity/lqr       --seeds 0-19 --quiet --no-figures
    .venv/bin/seatstack study --out out/fidelity/lqr-paper --seeds 0-19 --quiet --no-figures \\
        --controller lqr-paper
    .venv/bin/seatstack study --out out/fidelity/skyhook   --seeds 0-19 --quiet --no-figures \\
        --controller skyhook
    .venv/bin/python docs/fidelity_tables.py --studies out/fidelity --seeds 0-19 \\
        > out/fidelity/tables.md

Sections (``--only a,b``): table2 gain bands aw crossings control tyre psd peaks rms wear
mass road sensitivity guard. The sections aw, control, rms, wear and mass (and part of tyre) read
``<studies>/<controller>/results.json``; the others run the offline engine
(:func:`seat_study.engine.run_scenario`) themselves with the same seeds and 250 m roads.
Nothing here is a stored result: every number is computed when the script runs.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import signal

from road_profile.iso8608 import RoadClass, road_class
from road_profile.synthesis import RoadSpec, SyntheticRoad
from seat_control.closed_loop import simulate
from seat_control.comfort.bands import BANDS, classify
from seat_control.comfort.metrics import evaluate, weighted_acceleration
from seat_control.lqr import PAPER_K, PAPER_WEIGHTS, BrysonWeights, design_lqr
from seat_study.engine import (PAPER_SCENARIOS, Scenario, controller_for, road_samples,
                              run_scenario)
from seat_sim.discrete import discretize
from seat_sim.model import FA, Z1, Z1D, Z2, Z2D, continuous_model, damped_natural_frequencies_hz
from seat_sim.params import TABLE1
from seat_sim.tyre import dynamic_tyre_force_n

ACTIVE = ("lqr", "lqr-paper", "skyhook")
FIG_SCENARIOS = (("A", 120.0), ("B", 100.0), ("C", 80.0), ("D", 40.0), ("D", 60.0))
FS_HZ = 1000.0
#: Lower bound of each Table 4 band [m/s^2]: the value at which a rising aw_rms "gets" there.
ONSET = {b.label: b.lower_m_s2 for b in BANDS}
#: Upper bound of each band: where it stops applying.
UPPER = {b.label: b.upper_m_s2 for b in BANDS}


# ----------------------------------------------------------------------------- helpers
def parse_seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    cell = lambda c: f"{c:g}" if isinstance(c, float) else str(c)  # noqa: E731
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def ms(a) -> str:
    a = np.asarray(a, dtype=float)
    return f"{a.mean():.3f} ± {a.std(ddof=1):.3f}" if a.size > 1 else f"{a.mean():.3f}"


def pct(a, q=(10, 50, 90), fmt="{:.2f}") -> str:
    p = np.percentile(np.asarray(a, dtype=float), q)
    return " / ".join(fmt.format(v) for v in p)


def bands(aw: float) -> str:
    return ", ".join(classify(aw))


def run(cls, v, ctrl, seed, distance_m, **kw):
    return run_scenario(Scenario(road_class=cls, speed_kmh=float(v), seed=seed,
                                 controller=ctrl, distance_m=distance_m, **kw))


def crossing_speed(speeds, aw, threshold):
    """First speed [km/h] where ``aw`` rises through ``threshold``.

    aw^2 is interpolated linearly in speed (for a w = 2 road the seat's mean square grows
    about linearly with speed). Returns a float, or a string when the threshold is never
    crossed inside the grid ("< v_min" or "> v_max").
    """
    v = np.asarray(speeds, dtype=float)
    a2 = np.asarray(aw, dtype=float) ** 2
    t2 = threshold ** 2
    if a2[0] >= t2:
        return f"< {v[0]:g}"
    for i in range(1, len(v)):
        if a2[i] >= t2:
            return float(v[i - 1] + (t2 - a2[i - 1]) * (v[i] - v[i - 1]) / (a2[i] - a2[i - 1]))
    return f"> {v[-1]:g}"


def fmt_speed(x) -> str:
    return f"{x:.0f}" if isinstance(x, float) else x


def seed_spread(values) -> str:
    """Median and P10-P90 of per-seed crossing speeds (strings count as censored)."""
    nums = [x for x in values if isinstance(x, float)]
    cens = [x for x in values if not isinstance(x, float)]
    if not nums:
        return f"none crossed ({len(cens)} seeds: {sorted(set(cens))[0]})"
    s = f"{np.median(nums):.0f} [{np.percentile(nums, 10):.0f}-{np.percentile(nums, 90):.0f}]"
    if cens:
        s += f"; {len(cens)} seeds {', '.join(sorted(set(cens)))}"
    return s


class Studies:
    """The three results.json files of ``seatstack study``."""

    def __init__(self, root: Path):
        self.root = root
        self.docs = {}
        for c in ACTIVE:
            p = root / c / "results.json"
            if not p.exists():
                sys.exit(f"ERROR: {p} not found; run the seatstack study commands in this "
                         "script's docstring first")
            self.docs[c] = json.loads(p.read_text())

    def runs(self, ctrl):
        g = defaultdict(dict)
        for r in self.docs[ctrl]["runs"]:
            g[(r["road_class"], r["speed_kmh"], r["suspension"])][r["seed"]] = r
        return g

    def sweep(self, ctrl, name):
        return self.docs[ctrl]["wear_sweep" if name == "wear" else "mass_sweep"]


# ----------------------------------------------------------------------------- sections
def sec_table2(a):
    f = damped_natural_frequencies_hz(TABLE1)
    paper = (1.2791, 2.1403, 9.4987)
    rows = [[n, f"{p:.4f}", f"{x:.4f}", f"{x - p:+.4f}"]
            for n, p, x in zip(("m1 seat + driver", "m2 sprung", "m3 unsprung"), paper, f)]
    A6 = _row4_printed(continuous_model(TABLE1).A)[:6, :6]
    ev = np.linalg.eigvals(A6)
    f4 = np.sort(ev.imag[ev.imag > 0]) / (2 * np.pi)
    return ("### Table 2: damped natural frequencies [Hz]\n\n" + table(
        ["mass", "paper", "ours", "ours - paper"], rows) + "\n\nWith row 4 of A as printed "
        "in eq. (9): " + ", ".join(f"{x:.4f}" for x in f4) + " Hz.\n\n"
        + _actuator_line())


def _actuator_line():
    ta = TABLE1.Ta
    g = {f: 1 / np.sqrt(1 + (2 * np.pi * f * ta) ** 2) for f in (1.0, 4.0, 8.0)}
    return (f"Actuator (eq. 4): corner 1/(2 pi Ta) = {1 / (2 * np.pi * ta):.2f} Hz; "
            "steady-state-normalised gain " + ", ".join(f"{v:.2f} at {f:g} Hz"
                                                      for f, v in g.items()) + ".")


def _poles_str(K):
    ss = continuous_model(TABLE1)
    ev = np.linalg.eigvals(ss.A - ss.B @ np.asarray(K)[None, :])
    ev = sorted(ev[ev.imag >= 0], key=lambda z: abs(z))
    out = []
    for z in ev:
        if abs(z.imag) > 1e-9:
            out.append(f"{z.imag / (2 * np.pi):.3f} Hz ζ={-z.real / abs(z):.3f}")
        else:
            out.append(f"real {z.real:.2f}/s")
    return "; ".join(out)


def _row4_printed(A):
    """A with row 4 as printed in eq. (9) (k1/c1 and k2/c2 columns swapped)."""
    p = TABLE1
    A = A.copy()
    A[3, :6] = [p.k2 / p.m2, p.c2 / p.m2, -(p.k1 + p.k2) / p.m2, -(p.c1 + p.c2) / p.m2,
                p.k1 / p.m2, p.c1 / p.m2]
    return A


def _printed_variant_K(row4_swap, row2_no_fa, b_k3, weights=PAPER_WEIGHTS):
    import control
    p, ss = TABLE1, continuous_model(TABLE1)
    A, B, C = ss.A.copy(), ss.B.copy(), ss.C.copy()
    if row4_swap:
        A = _row4_printed(A)
    if row2_no_fa:
        A[1, 6] = 0.0
    if b_k3:
        B[6, 0] = p.k3 / p.m3
    C[2, :6] = A[1, :6]          # eq. (10) as printed keeps +1/m1 in C
    Q = C.T @ weights.Qy @ C
    K, _, _ = control.lqr(A, B, (Q + Q.T) / 2, weights.Qu)
    return np.asarray(K).ravel()


def sec_gain(a):
    ours = design_lqr().K
    # eq. (18) with alpha instead of alpha^2: q_i = alpha_i / y_i,max^2
    unsq = design_lqr(w=BrysonWeights(alpha=tuple(np.sqrt(PAPER_WEIGHTS.alpha)))).K
    rows = []
    for name, K in (("printed eq. (22) (`lqr-paper`)", PAPER_K), ("ours, eq. (18) as printed "
                    "(`lqr`)", ours), ("ours, q_i = α_i / y_i,max² (α not squared)", unsq)):
        rows.append([name] + [f"{k:.4f}" for k in K])
    out = ["### Eq. (22): the gain K (u = -K x)", "",
           table(["gain", "k11 z1", "k12 z1dot", "k13 z2", "k14 z2dot", "k15 z3", "k16 z3dot",
                  "k17 Fa"], rows), ""]
    dev = np.abs(unsq - PAPER_K)
    out.append(f"Largest |K(α unsquared) - printed K| = {dev.max():.2e}; "
               f"rounded to 4 decimals the two are {'identical' if np.allclose(np.round(unsq, 4), PAPER_K) else 'different'}."
               f" Relative difference of `lqr` from printed: "
               + ", ".join(f"{(o - p) / abs(p):+.0%}" for o, p in zip(ours, PAPER_K)) + ".")
    out += ["", "Closed-loop poles of A - B K on the model of docs/model.md (upper half-plane):",
            "", table(["gain", "poles"], [["passive (K = 0)", _poles_str(np.zeros(7))],
                                          ["printed K", _poles_str(PAPER_K)],
                                          ["ours (`lqr`)", _poles_str(ours)]])]
    # how the unsquared alpha was found: fit the three output weights to the printed K
    from scipy.optimize import minimize
    import control
    ss = continuous_model(TABLE1)

    def misfit(log_q):
        Q = ss.C.T @ np.diag(np.exp(log_q)) @ ss.C
        K = np.asarray(control.lqr(ss.A, ss.B, (Q + Q.T) / 2, [[1.0]])[0]).ravel()
        return float(np.linalg.norm((K - PAPER_K) / PAPER_K))

    q0 = np.log(np.diag(PAPER_WEIGHTS.Qy))
    fit = minimize(misfit, q0, method="Nelder-Mead",
                   options={"maxiter": 4000, "xatol": 1e-8, "fatol": 1e-10})
    qa = np.array(PAPER_WEIGHTS.alpha) / np.array(PAPER_WEIGHTS.y_max) ** 2
    out += ["", "Fit of diag(Qy) (Qu = 1) to the printed K, started from eq. (18) as printed "
            f"{np.round(np.exp(q0), 4).tolist()}: q = {np.round(np.exp(fit.x), 4).tolist()}, "
            f"relative misfit {fit.fun:.4f}; alpha_i / y_i,max^2 = {np.round(qa, 4).tolist()}."]
    f = np.array([0.3, 0.5, 1.0, 1.28, 1.5, 2.0, 2.14, 3.0, 4.0, 6.0, 8.0, 10.0])

    def acc_gain(K):
        Acl = ss.A - ss.B @ np.asarray(K)[None, :]
        return np.abs([ss.C[2] @ np.linalg.solve(2j * np.pi * fi * np.eye(7) - Acl, ss.H[:, 0])
                       for fi in f])
    g0 = acc_gain(np.zeros(7))
    rows = [[name] + [f"{x:.2f}" for x in acc_gain(K) / g0]
            for name, K in (("ours (`lqr`)", ours), ("printed K", PAPER_K))]
    out += ["", "Road-to-seat-acceleration gain of the loop relative to the passive seat:", "",
            table(["gain"] + [f"{x:g} Hz" for x in f], rows)]
    rows = []
    unsq_w = BrysonWeights(alpha=tuple(np.sqrt(PAPER_WEIGHTS.alpha)))
    for v in [(s, f, b) for s in (0, 1) for f in (0, 1) for b in (0, 1)]:
        row = [("swapped" if v[0] else "eq. (2)"), ("no +1/m1" if v[1] else "+1/m1"),
               ("k3/m3" if v[2] else "ka/Ta")]
        for w in (PAPER_WEIGHTS, unsq_w):
            K = _printed_variant_K(*v, weights=w)
            row.append(f"{np.linalg.norm(K - PAPER_K) / np.linalg.norm(PAPER_K):.3f}")
        rows.append(row)
    out += ["", "LQR designed on the printed typos of eq. (9), alone and combined "
            "(first row = the model of docs/model.md); relative distance ‖K - K22‖/‖K22‖ "
            "from the printed gain:", "",
            table(["A row 4", "A row 2", "B[7]", "weights α² (as printed)",
                   "weights α (unsquared)"], rows)]
    return "\n".join(out)


def sec_bands(a):
    rows = [[b.label, f"{b.lower_m_s2:g}", f"{b.upper_m_s2:g}"] for b in BANDS]
    probes = [0.3, 0.315, 0.5, 0.55, 0.63, 0.8, 0.9, 1.0, 1.25, 1.3, 2.0]
    return ("### Table 4 bands as implemented ([lower, upper), overlapping)\n\n"
            + table(["label", "lower m/s²", "upper m/s²"], rows) + "\n\n"
            + table(["aw_rms m/s²", "classify()"], [[p, bands(p)] for p in probes]))


def sec_aw(a):
    st = a.studies
    g = {c: st.runs(c) for c in ACTIVE}
    rows = []
    worse = {c: 0 for c in ACTIVE}
    total = 0
    for cls, v in PAPER_SCENARIOS:
        key = (cls, float(v))
        p = g["lqr"][key + ("passive",)]
        paw = np.array([p[s]["aw_rms"] for s in sorted(p)])
        row = [cls, v, ms(paw), bands(paw.mean())]
        for c in ACTIVE:
            act = g[c][key + ("active",)]
            aaw = np.array([act[s]["aw_rms"] for s in sorted(p)])
            worse[c] += int(np.sum(aaw >= paw))
            row += [ms(aaw), f"{100 * (1 - aaw.mean() / paw.mean()):.0f} %"]
        total += len(paw)
        row.append(bands(np.mean([g["lqr"][key + ("active",)][s]["aw_rms"] for s in p])))
        row.append(bands(np.mean([g["lqr-paper"][key + ("active",)][s]["aw_rms"] for s in p])))
        rows.append(row)
    n = len(st.docs["lqr"]["config"]["seeds"])
    out = [f"### Weighted RMS a_w [m/s²], 250 m, mean ± s.d. over {n} seeds", "",
           table(["class", "km/h", "passive", "passive band", "lqr", "red.", "lqr-paper",
                  "red.", "skyhook", "red.", "lqr band", "lqr-paper band"], rows), "",
           "Runs (scenario x seed) where the active seat is NOT better than the passive one: "
           + ", ".join(f"{c}: {worse[c]}/{total}" for c in ACTIVE) + ".",
           "", "Seed scatter s.d./mean over all scenarios: " + ", ".join(
               f"{c} {min(v):.1%}-{max(v):.1%}" for c, v in _cv(st).items()) + "."]
    return "\n".join(out)


def _cv(st):
    out = {}
    for c in ACTIVE:
        for agg in st.docs[c]["aggregate"]:
            name = "passive" if agg["suspension"] == "passive" else c
            out.setdefault(name, []).append(agg["aw_rms_std"] / agg["aw_rms_mean"])
    return out


def _aw_grid(cls, speeds, ctrls, seeds, distance_m, road_cls=None):
    """aw_rms[ctrl] : (n_seeds, n_speeds)."""
    out = {c: np.empty((len(seeds), len(speeds))) for c in ctrls}
    for i, s in enumerate(seeds):
        for j, v in enumerate(speeds):
            for c in ctrls:
                kw = {}
                if road_cls is not None:
                    kw["road"] = RoadSpec(road_class=road_cls, seed=s)
                out[c][i, j] = run(cls, v, c, s, distance_m, **kw).summary["aw_rms"]
    return out


GRIDS = {
    "B": (40, 60, 80, 87, 100, 120, 140, 160, 180, 200, 220, 240),
    "C": (30, 40, 50, 60, 63, 70, 80, 90, 100, 110, 120),
    "D": (20, 25, 30, 35, 40, 50, 60, 70, 80),
}

#: (paper statement, class, suspension, band label, paper speed km/h or None)
CLAIMS = (
    ("B passive 'a little uncomfortable at 87 km/h'", "B", "passive", "a little uncomfortable",
     87),
    ("B active never uncomfortable, 'comfortable even at 120 km/h'", "B", "active",
     "a little uncomfortable", None),
    ("C passive 'fairly uncomfortable at 50 km/h'", "C", "passive", "fairly uncomfortable", 50),
    ("C active 'a little uncomfortable at 63 km/h'", "C", "active", "a little uncomfortable", 63),
    ("D passive 'uncomfortable' at 40 and 60 km/h", "D", "passive", "uncomfortable", None),
    ("D active 'fairly uncomfortable' at 40 and 60 km/h", "D", "active", "fairly uncomfortable",
     None),
)


def sec_crossings(a):
    seeds, dist = a.seeds, a.distance
    ctrls = ("passive",) + ACTIVE
    grids = {cls: _aw_grid(cls, GRIDS[cls], ctrls, seeds, dist) for cls in GRIDS}
    out = [f"### Section 3.2 comfort statements: speed where OUR curve enters the band "
           f"({len(seeds)} seeds, {dist:g} m)", "",
           "Threshold = lower bound of the named Table 4 band (0.315 'a little', 0.5 'fairly', "
           "0.8 'uncomfortable'). 'mean curve' = crossing of the seed-mean aw_rms; 'per seed' "
           "= median [P10-P90] of each seed's own crossing (same road, all speeds).", ""]
    rows = []
    for text, cls, susp, label, v_paper in CLAIMS:
        speeds = GRIDS[cls]
        for c in (("passive",) if susp == "passive" else ACTIVE):
            aw = grids[cls][c]
            thr = ONSET[label]
            vx = crossing_speed(speeds, aw.mean(0), thr)
            per = [crossing_speed(speeds, aw[i], thr) for i in range(aw.shape[0])]
            rows.append([text, c, f"{thr:g}", fmt_speed(vx), seed_spread(per)])
    out.append(table(["paper", "controller", "threshold m/s²", "mean curve km/h",
                      "per seed km/h"], rows))
    # values at the speeds the paper names
    rows = []
    probes = (("B", 87, "passive"), ("B", 100, "active"), ("B", 120, "active"),
              ("C", 50, "passive"), ("C", 63, "active"), ("D", 40, "passive"),
              ("D", 60, "passive"), ("D", 40, "active"), ("D", 60, "active"))
    for cls, v, susp in probes:
        j = GRIDS[cls].index(v)
        for c in (("passive",) if susp == "passive" else ACTIVE):
            aw = grids[cls][c][:, j]
            rows.append([cls, v, c, ms(aw), bands(aw.mean()),
                         ", ".join(f"{lab}: {sum(lab in classify(x) for x in aw)}"
                                   for lab in ("comfortable", "a little uncomfortable",
                                               "fairly uncomfortable", "uncomfortable",
                                               "very uncomfortable") if
                                   any(lab in classify(x) for x in aw))])
    out += ["", "Our aw_rms at the speeds the paper names:", "",
            table(["class", "km/h", "controller", "aw_rms mean ± s.d.", "band of the mean",
                   "seeds per band (overlaps count twice)"], rows)]
    # exclusive reading of 'fairly uncomfortable': leaving 'a little uncomfortable' (0.63)
    aw = grids["C"]["passive"]
    vx = crossing_speed(GRIDS["C"], aw.mean(0), UPPER["a little uncomfortable"])
    per = [crossing_speed(GRIDS["C"], aw[i], UPPER["a little uncomfortable"])
           for i in range(aw.shape[0])]
    out += ["", f"Other reading of 'C passive fairly uncomfortable' (only that band, i.e. "
            f"aw_rms >= 0.63): mean curve {fmt_speed(vx)} km/h, per seed {seed_spread(per)}."]
    # the D active upper edge: leaving 'fairly uncomfortable'
    for c in ACTIVE:
        aw = grids["D"][c]
        vx = crossing_speed(GRIDS["D"], aw.mean(0), UPPER["fairly uncomfortable"])
        out.append(f"D {c}: mean curve leaves 'fairly uncomfortable' (1.0) at {fmt_speed(vx)} "
                   "km/h.")
    # hypothesis: the paper's B road is 32e-6 (ISO A/B boundary) instead of Table 3's 16e-6
    b32 = RoadClass("B32", 32e-6)
    g32 = _aw_grid("B", GRIDS["B"], ("passive",) + ACTIVE, seeds, dist, road_cls=b32)
    rows = []
    for c in ("passive",) + ACTIVE:
        aw = g32[c]
        vx = crossing_speed(GRIDS["B"], aw.mean(0), 0.315)
        j = GRIDS["B"].index(120)
        rows.append([c, fmt_speed(vx), seed_spread([crossing_speed(GRIDS["B"], aw[i], 0.315)
                                                    for i in range(aw.shape[0])]),
                     ms(aw[:, j])])
    out += ["", "Hypothesis (not verified): B road with Φ(n0) = 32e-6 m³ instead of Table 3's "
            "16e-6:", "", table(["controller", "0.315 crossing, mean curve km/h",
                                  "per seed km/h", "aw_rms at 120 km/h"], rows)]
    return "\n".join(out)


def sec_control(a):
    st = a.studies
    out = ["### Section 3.3: command u and actuator force Fa (per seed max over 250 m)", ""]
    rows = []
    for cls, v in PAPER_SCENARIOS:
        row = [cls, f"{v:g}"]
        for c in ACTIVE:
            rs = st.runs(c)[(cls, float(v), "active")]
            u = np.array([r["u_max_abs"] for r in rs.values()])
            fa = np.array([r["fa_max_abs"] for r in rs.values()])
            row += [pct(u, (10, 50, 90, 100)), f"{int(np.sum(u >= 1.0))}/{len(u)}",
                    f"{fa.max():.0f}"]
        rows.append(row)
    hdr = ["class", "km/h"]
    for c in ACTIVE:
        hdr += [f"{c} max abs u P10/P50/P90/max", "saturated", "max abs Fa N"]
    out.append(table(hdr, rows))
    # how much of the command answers the long road waves: the gains on the absolute
    # positions z1, z2, z3 do not sum to zero, so a constant elevation h already asks
    # u = -(k11 + k13 + k15) h
    rows = []
    for c in ("lqr", "lqr-paper"):
        K = controller_for(Scenario(controller=c)).K
        for cls, v in (("B", 100.0), ("C", 80.0), ("D", 40.0), ("D", 60.0)):
            low = []
            for s in a.seeds:
                u = run(cls, v, c, s, a.distance).trajectory.u
                f, p = _welch(u)
                low.append(p[f < 0.5].sum() / p.sum())
            rows.append([c, f"{K[[Z1, Z2, 4]].sum():.2f}", cls, v, f"{100 * np.mean(low):.0f} %"])
    out += ["", "Command answering long road waves (mean over seeds):", "",
            table(["controller", "k11 + k13 + k15 [1/m]", "class", "km/h",
                   "power of u below 0.5 Hz"], rows)]
    return "\n".join(out)


def _unilateral_check(cls, v, ctrl, seed, distance_m):
    """Re-run a drive with a tyre that cannot pull (wheel lift-off), next to the linear one.

    The plant gets an extra force input w on the wheel (ZOH, exact), and at each 1 ms step
    w = max(-Z_st, Z_dyn) - Z_dyn cancels the part of the linear tyre force that would pull
    the wheel to the road. Same road, same controller, same start.
    """
    from scipy.linalg import expm
    sc = Scenario(road_class=cls, speed_kmh=v, seed=seed, controller=ctrl, distance_m=distance_m)
    lin = run_scenario(sc)
    p, ss = TABLE1, continuous_model(TABLE1)
    n = 7
    M = np.zeros((n + 3, n + 3))
    M[:n, :n], M[:n, n], M[:n, n + 1] = ss.A, ss.B[:, 0], ss.H[:, 0]
    M[5, n + 2] = 1.0 / p.m3
    E = expm(M * sc.dt_s)
    Ad, Bd, Hd, Wd = E[:n, :n], E[:n, n], E[:n, n + 1], E[:n, n + 2]
    law = controller_for(sc)           # the same law, stroke guard included
    zeta = lin.trajectory.zeta
    x = lin.trajectory.x[0].copy()
    acc = np.empty(len(zeta))
    z1 = np.empty(len(zeta))
    air = 0
    zst = p.static_tyre_force_n
    for k in range(len(zeta)):
        acc[k] = ss.C[2] @ x
        z1[k] = x[Z1]
        u = law.command(x)
        zdyn = -p.k3 * (x[4] - zeta[k])
        w = max(-zst, zdyn) - zdyn
        air += w != 0.0
        x = Ad @ x + Bd * u + Hd * zeta[k] + Wd * w
    return ({"aw": lin.summary["aw_rms"]},
            {"aw": evaluate(acc, FS_HZ).aw_rms, "airborne_ms": int(air),
             "z1_max_diff_mm": 1e3 * float(np.max(np.abs(z1 - lin.trajectory.x[:, Z1])))})


def sec_tyre(a):
    st = a.studies
    g = st.runs("lqr")
    zst = TABLE1.static_tyre_force_n
    out = [f"### Section 3.1: total tyre force Z = Z_st - k3 (z3 - ζ), Z_st = {zst:.0f} N", ""]
    rows = []
    for cls, v in PAPER_SCENARIOS:
        row = [cls, f"{v:g}"]
        for susp in ("passive", "active"):
            t = np.array([r["tyre_force_min"] for r in g[(cls, float(v), susp)].values()])
            row += [f"{t.min() / 1e3:.1f}", f"{np.median(t) / 1e3:.1f}",
                    f"{int(np.sum(t <= 0))}/{len(t)}"]
        rows.append(row)
    out.append(table(["class", "km/h", "passive min kN", "passive median of min kN",
                      "passive seeds Z<=0", "lqr min kN", "lqr median of min kN",
                      "lqr seeds Z<=0"], rows))
    # D60 in detail, and the printed sign of eq. (26)
    rows, lost_rows = [], []
    for s in a.seeds:
        for c in ("passive", "lqr"):
            r = run("D", 60, c, s, a.distance)
            z = r.tyre_force_n
            lost = z <= 0
            zdyn = dynamic_tyre_force_n(r.trajectory.x, r.trajectory.zeta)
            printed = zst - zdyn            # eq. (26) with the printed + sign
            if lost.any():
                lost_rows.append((s, c))
            if lost.any() or (printed <= 0).any():
                edges = np.diff(np.concatenate(([0], lost.astype(int), [0])))
                runs_ = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
                rows.append([s, c, f"{z.min() / 1e3:.1f}", int(lost.sum()), len(runs_),
                             int(runs_.max()) if runs_.size else 0,
                             f"{printed.min() / 1e3:.1f}"])
    out += ["", f"D 60 km/h, seeds {a.seeds[0]}-{a.seeds[-1]}: the runs with Z <= 0 under "
            "either sign of eq. (26) (1 sample = 1 ms):", "",
            table(["seed", "controller", "min Z kN", "samples Z<=0", "intervals",
                   "longest ms", "min Z with printed + sign kN"], rows)]
    n_printed = 0
    for s in a.seeds:
        r = run("D", 60, "passive", s, a.distance)
        zdyn = dynamic_tyre_force_n(r.trajectory.x, r.trajectory.zeta)
        n_printed += int(np.any(zst - zdyn <= 0))
    out.append(f"\nWith the printed + sign, {n_printed}/{len(a.seeds)} D 60 passive seeds lose "
               "contact (the printed sign mirrors Z_dyn; it picks out other seeds).")
    rows = []
    for s, c in sorted({(r[0], r[1]) for r in lost_rows}):
        lin, uni = _unilateral_check("D", 60.0, c, s, a.distance)
        rows.append([s, c, f"{lin['aw']:.4f}", f"{uni['aw']:.4f}",
                     f"{100 * (uni['aw'] / lin['aw'] - 1):+.2f} %", uni["airborne_ms"],
                     f"{uni['z1_max_diff_mm']:.2f}"])
    out += ["", "Same runs with a tyre that can only push (Z = max(0, Z_st - k3 (z3 - ζ)), "
            "the wheel flies while Z = 0), against the linear model:", "",
            table(["seed", "controller", "aw_rms linear", "aw_rms unilateral tyre", "change",
                   "airborne ms", "max abs z1 difference mm"], rows)]
    rows = []
    for cls, v in FIG_SCENARIOS:
        d, dynr = [], []
        for s in a.seeds[:5]:
            zp = run(cls, v, "passive", s, a.distance).tyre_force_n
            za = run(cls, v, "lqr", s, a.distance).tyre_force_n
            d.append(np.max(np.abs(za - zp)))
            dynr.append(np.max(np.abs(zp - zst)))
        rows.append([cls, v, f"{np.max(d):.0f}", f"{np.max(dynr):.0f}",
                     f"{100 * np.max(np.array(d) / np.array(dynr)):.2f} %"])
    out += ["", "Influence of the active seat on the tyre force (seeds "
            f"{a.seeds[0]}-{a.seeds[min(4, len(a.seeds) - 1)]}):", "",
            table(["class", "km/h", "max abs(Z_lqr - Z_passive) N", "max abs Z_dyn N",
                   "ratio"], rows)]
    return "\n".join(out)


def _welch(x):
    return signal.welch(x, fs=FS_HZ, nperseg=8192, noverlap=4096)


def _predicted_peak_hz(cls, v_kmh, K):
    """Peak of |H_acc(f)|^2 S_zeta(f) for the linear loop (no saturation), seed-free."""
    ss = continuous_model(TABLE1)
    A = ss.A - ss.B @ np.asarray(K, dtype=float)[None, :]
    v = v_kmh / 3.6
    f = np.arange(0.2, 10.0, 0.002)
    rc = road_class(cls)
    spec = RoadSpec()
    f = f[(f >= spec.n_min_cycles_m * v) & (f <= spec.n_max_cycles_m * v)]
    H = np.array([ss.C[2] @ np.linalg.solve(2j * np.pi * fi * np.eye(7) - A, ss.H[:, 0])
                  for fi in f])
    S = rc.psd_m3(f / v) / v
    return f[np.argmax(np.abs(H) ** 2 * S)]


def sec_psd(a):
    out = ["### Fig. 7: peak of the seat acceleration PSD (Welch, Hann, 8192 samples = 0.122 Hz "
           "bins, 50 % overlap)", ""]
    rows = []
    for cls, v in (("B", 100.0), ("D", 60.0)):
        for c in ("passive",) + ACTIVE:
            P, Pw, pk, pkw = [], [], [], []
            for s in a.seeds:
                acc = run(cls, v, c, s, a.distance).trajectory.accel
                f, p = _welch(acc)
                _, pw = _welch(weighted_acceleration(acc, FS_HZ))
                P.append(p)
                Pw.append(pw)
                pk.append(f[np.argmax(p)])
                pkw.append(f[np.argmax(pw)])
            P, Pw = np.mean(P, 0), np.mean(Pw, 0)
            K = controller_for(Scenario(controller=c)).K
            rows.append([cls, v, c, f"{f[np.argmax(P)]:.2f}", f"{f[np.argmax(Pw)]:.2f}",
                         pct(pk), f"{_predicted_peak_hz(cls, v, K):.2f}",
                         f"{100 * P[f < 4].sum() / P.sum():.1f} %"])
    from seat_control.comfort import wk_magnitude_analog
    fw = np.array([1.0, 1.3, 2.0, 4.0])
    out.insert(1, "Wk magnitude (Annex A): " + ", ".join(
        f"{m:.3f} at {x:g} Hz" for x, m in zip(fw, wk_magnitude_analog(fw))) + ".\n")
    out.append(table(["class", "km/h", "controller", "seed-mean PSD peak Hz",
                      "weighted PSD peak Hz", "per-seed raw peak P10/P50/P90 Hz",
                      "predicted peak, abs(H)² S, Hz", "raw power below 4 Hz"], rows))
    return "\n".join(out)


def sec_peaks(a):
    out = ["### Fig. 9: peak seat displacement and velocity, seat stroke, actuator power", "",
           "z1, z1dot are absolute (inertial), as the paper's; stroke = z1 - z2; power = "
           "Fa (z1dot - z2dot). Median [max] over seeds of the per-run peak.", ""]
    rows = []
    for cls, v in FIG_SCENARIOS:
        for c in ("passive",) + ACTIVE:
            z, zd, stroke, pw = [], [], [], []
            for s in a.seeds:
                x = run(cls, v, c, s, a.distance).trajectory.x
                z.append(np.abs(x[:, Z1]).max())
                zd.append(np.abs(x[:, Z1D]).max())
                stroke.append(np.abs(x[:, Z1] - x[:, Z2]).max())
                pw.append(np.abs(x[:, FA] * (x[:, Z1D] - x[:, Z2D])).max())
            rows.append([cls, v, c] + [f"{np.median(q):.3f} [{np.max(q):.3f}]"
                                       for q in (z, zd, stroke)]
                        + [f"{np.median(pw):.0f} [{np.max(pw):.0f}]"])
    out.append(table(["class", "km/h", "controller", "max abs z1 m", "max abs z1dot m/s",
                      "max abs stroke m", "peak power W"], rows))
    return "\n".join(out)


def sec_rms(a):
    st = a.studies
    out = ["### Fig. 10: RMS seat displacement z1 and velocity z1dot (absolute), mean over "
           "seeds", ""]
    rows = []
    for cls, v in PAPER_SCENARIOS:
        key = (cls, float(v))
        p = st.runs("lqr")[key + ("passive",)]
        row = [cls, v, f"{1e3 * np.mean([r['z1_rms'] for r in p.values()]):.1f}",
               f"{1e3 * np.mean([r['z1dot_rms'] for r in p.values()]):.1f}"]
        for c in ("lqr", "lqr-paper"):
            act = st.runs(c)[key + ("active",)]
            nz = sum(act[s]["z1_rms"] < p[s]["z1_rms"] for s in p)
            nv = sum(act[s]["z1dot_rms"] < p[s]["z1dot_rms"] for s in p)
            row += [f"{1e3 * np.mean([r['z1_rms'] for r in act.values()]):.1f}",
                    f"{1e3 * np.mean([r['z1dot_rms'] for r in act.values()]):.1f}",
                    f"{nz}/{len(p)}, {nv}/{len(p)}"]
        rows.append(row)
    out.append(table(["class", "km/h", "passive z1 mm", "passive z1dot mm/s", "lqr z1 mm",
                      "lqr z1dot mm/s", "lqr lower (z1, z1dot)", "lqr-paper z1 mm",
                      "lqr-paper z1dot mm/s", "lqr-paper lower"], rows))
    return "\n".join(out)


def _sweep_table(a, name, key, fmtx):
    st = a.studies
    rows = []
    groups = defaultdict(list)
    for c in ACTIVE:
        for r in st.sweep(c, name):
            groups[(r["road_class"], r["speed_kmh"], r[key], r["suspension"], c)].append(
                r["aw_rms"])
    xs = sorted({k[2] for k in groups})
    for cls, v in (("A", 120.0), ("B", 100.0), ("C", 80.0), ("D", 60.0)):
        for x in xs:
            p = np.array(groups[(cls, v, x, "passive", "lqr")])
            row = [cls, f"{v:g}", fmtx(x), ms(p), bands(p.mean())]
            for c in ACTIVE:
                row.append(ms(groups[(cls, v, x, "active", c)]))
            rows.append(row)
    return table(["class", "km/h", key, "passive", "passive band"] + list(ACTIVE), rows), groups


def sec_wear(a):
    t, g = _sweep_table(a, "wear", "wear_factor", lambda x: f"{100 * x:.0f} %")
    out = ["### Fig. 13: seat wear (k1 and c1 scaled together; controller designed on the "
           "nominal plant)", "", t, "", "Change of aw_rms from 100 % to 50 % (mean over seeds, "
           "and seeds where it is positive = worse):", ""]
    rows = []
    for cls, v in (("A", 120.0), ("B", 100.0), ("C", 80.0), ("D", 60.0)):
        row = [cls, f"{v:g}"]
        for susp, c in (("passive", "lqr"),) + tuple(("active", c) for c in ACTIVE):
            d = np.array(g[(cls, v, 0.5, susp, c)]) - np.array(g[(cls, v, 1.0, susp, c)])
            row.append(f"{d.mean():+.3f} ({int(np.sum(d > 0))}/{len(d)})")
        rows.append(row)
    out.append(table(["class", "km/h", "passive", *ACTIVE], rows))
    p = np.array(g[("D", 60.0, 0.5, "passive", "lqr")])
    out.append(f"\nD 60 passive at 50 %: mean {p.mean():.3f} m/s², seeds >= 1.25 ('very "
               f"uncomfortable'): {int(np.sum(p >= 1.25))}/{len(p)}, seeds in the "
               f"uncomfortable/very uncomfortable overlap: "
               f"{int(np.sum((p >= 1.25) & (p < 1.6)))}/{len(p)}.")
    return "\n".join(out)


def sec_mass(a):
    t, g = _sweep_table(a, "mass", "driver_mass_kg", lambda x: f"{x:g} kg")
    out = ["### Fig. 14: driver mass (seat 20 kg + driver; controller designed for 80 kg)", "",
           t, "", "Relative change of aw_rms from 50 kg to 120 kg (mean over seeds):", ""]
    rows = []
    for cls, v in (("A", 120.0), ("B", 100.0), ("C", 80.0), ("D", 60.0)):
        row = [cls, f"{v:g}"]
        for susp, c in (("passive", "lqr"),) + tuple(("active", c) for c in ACTIVE):
            lo = np.mean(g[(cls, v, 50.0, susp, c)])
            hi = np.mean(g[(cls, v, 120.0, susp, c)])
            row.append(f"{100 * (hi / lo - 1):+.1f} %")
        rows.append(row)
    out.append(table(["class", "km/h", "passive", *ACTIVE], rows))
    return "\n".join(out)


def sec_road(a):
    x = np.arange(0.0, a.distance, 0.025)
    rows = []
    for name, cls, bound_m in (("A (8e-6)", "A", 0.010), ("B (16e-6)", "B", None),
                               ("C (128e-6)", "C", None), ("D (512e-6)", "D", 0.060),
                               ("ISO-A mean (16e-6)", RoadClass("ISO-A mean", 16e-6), 0.010)):
        pk = np.array([np.abs(SyntheticRoad(RoadSpec(road_class=cls, seed=s)).elevation_m(x)).max()
                       for s in a.seeds])
        inside = "" if bound_m is None else (
            f"{bound_m * 1e3:.0f} mm: {int(np.sum(pk <= bound_m))}/{len(pk)}")
        rows.append([name, pct(1e3 * pk, fmt="{:.1f}"), inside])
    return ("### Fig. 3a: max abs road elevation over the drive (dx 2.5 cm)\n\n"
            + table(["class (Φ(n0) m³)", "P10 / P50 / P90 mm", "seeds within the paper's bound"],
                    rows))


def sec_sensitivity(a):
    """How much some unknowns of the paper's set-up move aw_rms (C 80 and D 60, passive)."""
    out = ["### Sensitivity of aw_rms to unknowns of the paper's set-up (mean over seeds)", ""]
    rows = []
    for cls, v in (("B", 100.0), ("C", 80.0), ("D", 60.0)):
        for c in ("passive", "lqr-paper"):
            base, zero, warp = [], [], []
            for s in a.seeds:
                sc = Scenario(road_class=cls, speed_kmh=v, seed=s, controller=c,
                              distance_m=a.distance)
                r = run_scenario(sc)
                base.append(r.summary["aw_rms"])
                warp.append(evaluate(r.trajectory.accel, FS_HZ, prewarp=True).aw_rms)
                tr = simulate(discretize(TABLE1, 1e-3), controller_for(sc), road_samples(sc))
                zero.append(evaluate(tr.accel, FS_HZ).aw_rms)
            b = np.mean(base)
            rows.append([cls, v, c, f"{b:.3f}", f"{100 * (np.mean(zero) / b - 1):+.1f} %",
                         f"{100 * (np.mean(warp) / b - 1):+.2f} %"])
    out.append(table(["class", "km/h", "controller", "aw_rms (ours)",
                      "start at x = 0 instead of equilibrium", "pre-warped Wk"], rows))
    # the road band is not given in the paper: shorten the longest wavelength 90.9 m -> 20 m
    rows = []
    for cls, v in (("C", 80.0), ("D", 40.0), ("D", 60.0)):
        for c in ("passive", "lqr", "lqr-paper"):
            res = {}
            for name, nmin in (("0.011", 0.011), ("0.05", 0.05)):
                aw, sat = [], 0
                for s in a.seeds:
                    road = RoadSpec(road_class=cls, seed=s, n_min_cycles_m=nmin)
                    r = run_scenario(Scenario(road_class=cls, speed_kmh=v, seed=s, controller=c,
                                              distance_m=a.distance, road=road))
                    aw.append(r.summary["aw_rms"])
                    sat += r.summary["u_max_abs"] >= 1.0
                res[name] = (np.mean(aw), sat)
            rows.append([cls, v, c, f"{res['0.011'][0]:.3f}", f"{res['0.05'][0]:.3f}",
                         "" if c == "passive" else f"{res['0.011'][1]}/{len(a.seeds)}",
                         "" if c == "passive" else f"{res['0.05'][1]}/{len(a.seeds)}"])
    out += ["", "Road band lower limit n_min (the paper does not give its band): 0.011 "
            "cycles/m (ours, 90.9 m waves) against 0.05 cycles/m (20 m waves):", "",
            table(["class", "km/h", "controller", "aw_rms n_min 0.011", "aw_rms n_min 0.05",
                   "seeds saturated 0.011", "seeds saturated 0.05"], rows)]
    return "\n".join(out)


def sec_guard(a):
    """The stroke guard (core default, 0.05 m end stops) against the paper's unguarded loop."""
    out = ["### Stroke guard (`Scenario.stroke_limit_m`, core default 0.05 m) vs the paper's "
           "loop without it (0)", ""]
    rows = []
    for c in ACTIVE:
        worst, where, smax = 0.0, "", 0.0
        for cls, v in PAPER_SCENARIOS:
            for s in a.seeds:
                on = run(cls, v, c, s, a.distance)
                off = run(cls, v, c, s, a.distance, stroke_limit_m=0.0)
                d = abs(on.summary["aw_rms"] / off.summary["aw_rms"] - 1)
                x = off.trajectory.x
                smax = max(smax, float(np.abs(x[:, Z1] - x[:, Z2]).max()))
                if d > worst:
                    worst, where = d, f"{cls}{v:g} seed {s}"
        rows.append([c, f"{100 * worst:.2f} %" + (f" ({where})" if worst else ""),
                     f"{1e3 * smax:.1f}"])
    out.append(table(["controller", "largest aw_rms change, 14 scenarios x seeds",
                      "max abs stroke without guard mm"], rows))
    rows = []
    for cls, v in (("C", 80.0), ("D", 60.0)):
        for label, kw in (("wear 100 %", {}),
                          ("wear 50 %", {"plant": TABLE1.with_(k1=TABLE1.k1 * 0.5,
                                                               c1=TABLE1.c1 * 0.5)}),
                          ("driver 120 kg", {"plant": TABLE1.with_(m1=140.0)})):
            for c in ("passive",) + ACTIVE:
                res = {}
                for lim in (0.05, 0.0):
                    aw, st, hi = [], [], []
                    for s in a.seeds:
                        r = run_scenario(Scenario(road_class=cls, speed_kmh=v, seed=s,
                                                  controller=c, distance_m=a.distance,
                                                  design=TABLE1, stroke_limit_m=lim, **kw))
                        x = r.trajectory.x
                        aw.append(r.summary["aw_rms"])
                        st.append(np.abs(x[:, Z1] - x[:, Z2]).max())
                        f, p = _welch(r.trajectory.accel)
                        hi.append(p[f > 4.0].sum() / p.sum())
                    res[lim] = (np.mean(aw), np.median(st), np.max(st), np.mean(hi))
                rows.append([cls, v, label, c, f"{res[0.05][0]:.3f}", f"{res[0.0][0]:.3f}",
                             f"{1e3 * res[0.05][1]:.0f} [{1e3 * res[0.05][2]:.0f}]",
                             f"{1e3 * res[0.0][1]:.0f} [{1e3 * res[0.0][2]:.0f}]",
                             f"{100 * res[0.05][3]:.1f} % / {100 * res[0.0][3]:.1f} %"])
    rows = []
    worn = TABLE1.with_(k1=TABLE1.k1 * 0.5, c1=TABLE1.c1 * 0.5)
    for cls, v in (("A", 120.0), ("B", 100.0), ("C", 80.0), ("D", 60.0)):
        row = [cls, v]
        for c in ACTIVE:
            d = np.array([run(cls, v, c, s, a.distance, plant=worn, design=TABLE1,
                              stroke_limit_m=0.0).summary["aw_rms"]
                          - run(cls, v, c, s, a.distance, stroke_limit_m=0.0).summary["aw_rms"]
                          for s in a.seeds])
            row.append(f"{d.mean():+.3f} ({int(np.sum(d > 0))}/{len(d)})")
        rows.append(row)
    out += ["", "Without the guard: change of aw_rms from 100 % to 50 % wear (mean, and seeds "
            "where it is positive = worse):", "", table(["class", "km/h", *ACTIVE], rows)]
    out += ["", "Sweeps (seed means; stroke = median [max] over seeds of max abs(z1 - z2)):",
            "", table(["class", "km/h", "plant", "controller", "aw_rms guard", "aw_rms no guard",
                       "stroke guard mm", "stroke no guard mm",
                       "accel power above 4 Hz, guard / no guard"], rows)]
    return "\n".join(out)


SECTIONS = {
    "table2": sec_table2, "gain": sec_gain, "bands": sec_bands, "aw": sec_aw,
    "crossings": sec_crossings, "control": sec_control, "tyre": sec_tyre, "psd": sec_psd,
    "peaks": sec_peaks, "rms": sec_rms, "wear": sec_wear, "mass": sec_mass, "road": sec_road,
    "sensitivity": sec_sensitivity, "guard": sec_guard,
}
NEEDS_STUDIES = {"aw", "control", "tyre", "rms", "wear", "mass"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--studies", type=Path, default=Path("out/fidelity"),
                    help="folder holding lqr/, lqr-paper/, skyhook/ results.json")
    ap.add_argument("--seeds", default="0-19", help="seeds of the engine runs [0-19]")
    ap.add_argument("--distance", type=float, default=250.0, help="road length m [250]")
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections")
    a = ap.parse_args(argv)
    a.seeds = parse_seeds(a.seeds)
    names = [n.strip() for n in a.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"ERROR: unknown section {unknown[0]!r}; known: {', '.join(SECTIONS)}",
              file=sys.stderr)
        return 2
    a.studies = Studies(a.studies) if NEEDS_STUDIES & set(names) else None
    for n in names:
        print(SECTIONS[n](a), end="\n\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
