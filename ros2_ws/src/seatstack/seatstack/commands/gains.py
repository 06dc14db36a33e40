"""``seatstack gains``: the Bryson's-rule LQR gain, its closed-loop poles, and eq. (22)."""
from __future__ import annotations

import json

__all__ = ["add_parser", "run"]


def add_parser(p) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--y-max", type=float, nargs=3, metavar=("M", "M_S", "M_S2"),
                   default=None, help="Bryson maxima [0.05 0.5 5]")
    p.add_argument("--alpha", type=float, nargs=3, default=None, help="[0.4243 0.4243 0.8]")
    p.add_argument("--delta", type=float, default=None, help="[1]")


def run(args) -> int:
    import numpy as np

    from seat_control.lqr import PAPER_K, BrysonWeights, design_lqr
    from seat_sim.model import STATE_NAMES, STATE_UNITS, continuous_model
    from seat_sim.params import TABLE1
    base = BrysonWeights()
    w = BrysonWeights(tuple(args.y_max) if args.y_max else base.y_max,
                      tuple(args.alpha) if args.alpha else base.alpha,
                      args.delta if args.delta is not None else base.delta)
    d = design_lqr(TABLE1, w)
    ss = continuous_model(TABLE1)
    poles_paper = np.linalg.eigvals(ss.A - ss.B @ PAPER_K[None, :])
    poles = sorted(d.poles, key=lambda z: (abs(z), z.imag))
    if args.json:
        print(json.dumps({
            "K": [float(k) for k in d.K],
            "K_paper": [float(k) for k in PAPER_K],
            "poles": [[float(z.real), float(z.imag)] for z in poles],
            "poles_paper": [[float(z.real), float(z.imag)]
                            for z in sorted(poles_paper, key=lambda z: (abs(z), z.imag))],
            "weights": {"y_max": list(w.y_max), "alpha": list(w.alpha), "delta": w.delta},
            "K_alpha_unsquared": [float(k) for k in design_lqr(TABLE1, w,
                                                              alpha_squared=False).K],
        }))
        return 0
    print("LQR by Bryson's rule (eqs. 15-21), u = -K x, on the model of eqs. (1)-(4)")
    print(f"  y_max = {w.y_max}  alpha = {w.alpha}  delta = {w.delta}")
    if w.alpha_norm_warning():
        print(f"  note: {w.alpha_norm_warning()}")
    print(f"  {'state':<7} {'unit':<5} {'K (ours)':>12} {'K (eq. 22)':>12} {'diff':>8}")
    for name, unit, k, kp in zip(STATE_NAMES, STATE_UNITS, d.K, PAPER_K):
        gain_unit = f"1/{unit}"
        print(f"  {name:<7} {gain_unit:<5} {k:>12.4f} {kp:>12.4f} {100 * (k - kp) / kp:>7.1f}%")
    print("  closed-loop poles (ours)            |  with the paper's K")
    for z, zp in zip(poles, sorted(poles_paper, key=lambda z: (abs(z), z.imag))):
        print(f"    {z.real:>9.3f} {z.imag:>+9.3f}j rad/s ({abs(z) / 2 / np.pi:6.2f} Hz)"
              f"  |  {zp.real:>9.3f} {zp.imag:>+9.3f}j")
    k_unsq = design_lqr(TABLE1, w, alpha_squared=False).K
    dev = float(np.max(np.abs(k_unsq - PAPER_K) / np.abs(PAPER_K)))
    print("  Eq. (18) as printed (alpha squared) does not give the printed K; with alpha not")
    print(f"  squared the model gives it to {100 * dev:.3f} % (see docs/fidelity.md):")
    print("  K(alpha unsquared) = [" + ", ".join(f"{k:.4f}" for k in k_unsq) + "]")
    return 0
