"""A drive starts with the controller already answering: in lockstep, for every controller
(and the LQR on the Kalman estimate), the plant's own record shows a fresh command on each of
the first 100 steps. (In real time the same count is a benchmark figure: `seatstack bench
--start`, docs/performance.md.)"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from seat_common.interfaces import APPLIED_FRESH
from seat_analysis.extract import load_run

pytestmark = pytest.mark.ros

CASES = [("lqr",), ("lqr-paper",), ("mpc",), ("pid",), ("skyhook",), ("lqg",),
         ("lqr", "--estimator", "kalman")]


@pytest.mark.parametrize("case", CASES, ids=" ".join)
def test_the_first_100_steps_apply_fresh_commands(tmp_path, case):
    d = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "run", "--quiet", "--bag", str(d),
                        "--controller", *case, "--duration", "1", "--lockstep", "--no-rt",
                        "--no-offline"], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ))
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    run = load_run(d)
    first = run.applied_why[:100]
    assert len(first) == 100
    assert np.all(first == APPLIED_FRESH), np.flatnonzero(first != APPLIED_FRESH)
    assert np.all(run.applied_age[:100] == 0)
