"""CSV accelerometer logs and the ``seatstack comfort`` command.

The reader is tested in-process (every error path); the command in-process through
``seatstack.cli.main`` (the framework's ERROR handling included) and as two real ``seatstack``
subprocesses, started concurrently once per module because each one pays the scipy import.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from seat_control.comfort import read_accel_csv
from seat_control.errors import ComfortInputError
from seatstack.cli import main

SEATSTACK = Path(sys.executable).parent / "seatstack"   # the console script of this venv
FS_HZ = 1000.0
WK_8HZ = 1.036  # ISO 2631-1 Table 3


def write_csv(path: Path, t, a, *, header: str | None = "time_s,accel_m_s2", sep: str = ",",
              fmt: str = "%.6f") -> Path:
    lines = [] if header is None else [header]
    lines += [f"{fmt % ti}{sep}{fmt % ai}" for ti, ai in zip(t, a)]
    path.write_text("\n".join(lines) + "\n")
    return path


def sine_csv(path: Path, *, duration_s: float = 20.0, amp: float = 1.0, **kw) -> Path:
    t = np.arange(int(duration_s * FS_HZ)) / FS_HZ
    return write_csv(path, t, amp * np.sin(2 * np.pi * 8.0 * t), **kw)


def good_rows(n: int = 200, fs_hz: float = 100.0) -> list[str]:
    return [f"{i / fs_hz:.4f},{math.sin(i / 7):.5f}" for i in range(n)]


# -- reader: good input -------------------------------------------------------------------------

def test_read_comma_with_header(tmp_path):
    log = read_accel_csv(sine_csv(tmp_path / "a.csv"))
    assert log.fs_hz == 1000.0 and log.accel_m_s2.shape == (20000,)
    assert log.time_s[0] == 0.0


def test_read_whitespace_no_header_comments_and_blank_lines(tmp_path):
    rows = [r.replace(",", "\t ") for r in good_rows()]
    p = tmp_path / "w.txt"
    body = "\n".join(rows[:100]) + "\n\n" + "\n".join(rows[100:])
    p.write_text("# logged on the bench\n\n" + body)
    log = read_accel_csv(p)
    assert log.accel_m_s2.size == 200 and log.fs_hz == pytest.approx(100.0)


def test_read_headerless_log_with_a_byte_order_mark_keeps_its_first_row(tmp_path):
    """Spreadsheet exports start with a UTF-8 byte-order mark; read as plain utf-8 it glued
    onto the first number, which then looked like a header, and the first sample was lost."""
    rows = good_rows()
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + "\n".join(rows).encode() + b"\n")
    log = read_accel_csv(p)
    assert log.accel_m_s2.size == 200 and log.time_s[0] == 0.0
    assert log.accel_m_s2[0] == pytest.approx(float(rows[0].split(",")[1]))


def test_read_accepts_jitter_within_1_percent(tmp_path):
    t = np.arange(2000) / FS_HZ
    t[1:-1] += 0.004e-3 * np.sin(np.arange(1, 1999))  # up to 0.8 % of a step
    log = read_accel_csv(write_csv(tmp_path / "j.csv", t, np.zeros(2000), fmt="%.9f"))
    assert log.fs_hz == pytest.approx(FS_HZ, rel=1e-6)


# -- reader: every error path -------------------------------------------------------------------

def _write(tmp_path: Path, body: str, name: str = "bad.csv") -> Path:
    p = tmp_path / name
    p.write_text(body)
    return p


def test_missing_file(tmp_path):
    with pytest.raises(ComfortInputError, match=r"nope\.csv: file not found"):
        read_accel_csv(tmp_path / "nope.csv")


def test_directory(tmp_path):
    with pytest.raises(ComfortInputError, match="is a directory"):
        read_accel_csv(tmp_path)


def test_not_text(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81" * 100)
    with pytest.raises(ComfortInputError, match="not a text"):
        read_accel_csv(p)


@pytest.mark.parametrize("body, match", [
    ("", "no data rows"),
    ("time_s,accel_m_s2\n", "no data rows"),
    ("t,a\n" + "\n".join(good_rows()[:3]) + "\n0.03,1.0,2.0\n",
     r"line 5: expected 2 columns.*found 3"),
    ("t,a\n0.0\n", r"line 2: expected 2 columns.*found 1"),
    ("t,a\n" + "\n".join(good_rows()[:3]) + "\n0.03,abc\n", r"line 5: value 'abc' is not a number"),
    ("t,a\n" + "\n".join(good_rows()[:3]) + "\n0.03,nan\n", r"line 5: non-finite value"),
    ("t,a\n" + "\n".join(good_rows()[:3]) + "\n0.03,-inf\n", r"line 5: non-finite value"),
    ("\n".join(good_rows(30)), r"too few samples: 30 rows, need at least 50"),
    ("\n".join(good_rows(80)), r"too few samples: 80 rows = 0\.8 s at 100 Hz, need at least 1 s"),
    ("\n".join(good_rows(100, fs_hz=20.0)), r"sample rate 20 Hz is too low.*at least 50 Hz"),
])
def test_bad_content(tmp_path, body, match):
    p = _write(tmp_path, body)
    with pytest.raises(ComfortInputError, match=match) as exc:
        read_accel_csv(p)
    msg = str(exc.value)
    assert str(p) in msg and "\n" not in msg


def test_non_increasing_time(tmp_path):
    rows = good_rows()
    rows[50] = rows[49]  # repeated time stamp, data line 51
    with pytest.raises(ComfortInputError,
                       match=r"line 51: time 0\.49 s is not after.*strictly increasing"):
        read_accel_csv(_write(tmp_path, "\n".join(rows)))
    rows = good_rows()
    rows[60] = "0.1000,0.0"
    with pytest.raises(ComfortInputError, match=r"line 61: .*strictly increasing"):
        read_accel_csv(_write(tmp_path, "\n".join(rows)))


def test_non_uniform_time(tmp_path):
    t = np.arange(2000) / FS_HZ
    t[1000:] += 0.5e-3  # one step of 1.5 ms among 1 ms steps
    p = write_csv(tmp_path / "gap.csv", t, np.zeros(2000), header=None, fmt="%.6f")
    with pytest.raises(ComfortInputError, match=r"line 1001: non-uniform time axis.*more than 1%"):
        read_accel_csv(p)


# -- command, in process ------------------------------------------------------------------------

def test_cli_json_in_process(tmp_path, capsys):
    p = sine_csv(tmp_path / "s.csv")
    assert main(["comfort", str(p), "--json", "--settle", "5", "--exposure-hours", "4"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    d = json.loads(out[0])
    assert d["aw_rms"] == pytest.approx(WK_8HZ / math.sqrt(2), rel=3e-3)
    assert d["a8"] == pytest.approx(d["aw_rms"] * math.sqrt(0.5))
    assert d["duration_s"] == pytest.approx(15.0) and d["fs_hz"] == 1000.0
    assert d["comfort"] == ["fairly uncomfortable"]


def test_cli_text_table_in_process(tmp_path, capsys):
    p = sine_csv(tmp_path / "s.csv", amp=0.5)
    assert main(["comfort", str(p), "--settle", "5", "--exposure-hours", "2"]) == 0
    out = capsys.readouterr().out
    assert "aw_rms" in out and "m/s^2" in out and "m/s^1.75" in out and "Hz" in out
    assert "a little uncomfortable" in out
    assert "A(2 h -> 8 h)" in out


def test_cli_missing_file_in_process(tmp_path, capsys):
    assert main(["comfort", str(tmp_path / "missing.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ERROR: {tmp_path / 'missing.csv'}: file not found"]


@pytest.mark.parametrize("args, match", [
    (["--exposure-hours", "0"], "exposure_h must be"),
    (["--settle", "19.5"], "record too short"),
    (["--settle", "-1"], "settle_s must be"),
])
def test_cli_bad_options_in_process(tmp_path, capsys, args, match):
    p = sine_csv(tmp_path / "s.csv")
    assert main(["comfort", str(p), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ERROR: ") and match in err[0]


# -- command, real subprocesses -----------------------------------------------------------------

@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    """Run the subprocess cases concurrently (each pays the scipy import, seconds on a busy box);
    returns name -> (returncode, stdout, stderr)."""
    d = tmp_path_factory.mktemp("cli")
    good = sine_csv(d / "good.csv", amp=0.5)
    nan = d / "nan.csv"
    nan.write_text("time_s,accel_m_s2\n0.000,0.1\n0.001,nan\n")
    cases = {
        "json": [str(good), "--json", "--settle", "5"],
        "nan": [str(nan), "--json"],
    }
    procs = {name: subprocess.Popen([str(SEATSTACK), "comfort", *args], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, args in cases.items()}
    results = {}
    for name, p in procs.items():
        out, err = p.communicate(timeout=120)
        results[name] = (p.returncode, out, err)
    return results


@pytest.mark.slow
def test_subprocess_json(cli_runs):
    rc, out, err = cli_runs["json"]
    assert rc == 0, err
    d = json.loads(out)  # exactly one JSON object
    for key in ("aw_rms", "mtvv", "vdv", "crest_factor", "duration_s", "comfort", "fs_hz",
                "peak", "a8", "vdv_exposure", "a8_status", "vdv_status", "notes"):
        assert key in d
    amp = 0.5
    assert d["aw_rms"] == pytest.approx(WK_8HZ * amp / math.sqrt(2), rel=3e-3)
    assert d["mtvv"] == pytest.approx(d["aw_rms"], rel=1e-3)
    assert d["vdv"] == pytest.approx((3 / 8) ** 0.25 * WK_8HZ * amp * 15.0**0.25, rel=3e-3)
    assert d["crest_factor"] == pytest.approx(math.sqrt(2), rel=5e-3)
    assert d["duration_s"] == pytest.approx(15.0)
    assert d["comfort"] == ["a little uncomfortable"]
    assert d["fs_hz"] == 1000.0


@pytest.mark.slow
def test_subprocess_bad_input_is_one_error_line(cli_runs):
    rc, out, err = cli_runs["nan"]
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR: ")
    assert "nan.csv: line 3: non-finite value" in lines[0]
    assert "Traceback" not in err
