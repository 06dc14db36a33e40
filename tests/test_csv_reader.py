"""The one numeric-CSV reader (``seat_common.csvtable``) and its two users, the accelerometer
log reader (``seat_control.comfort.csvlog``) and the measured road (``road_profile.csv_road``).

Issue 11: the two readers had their own parsing and drifted; a headerless log written with a
UTF-8 byte-order mark lost its first row.
"""
from __future__ import annotations

import numpy as np
import pytest

from road_profile import MeasuredRoad, RoadError
from seat_common.csvtable import (CsvColumnsError, CsvFileError, CsvTableError, CsvValueError,
                                  read_csv_table)
from seat_control.comfort.csvlog import read_accel_csv
from seat_control.errors import ComfortInputError

FS_HZ = 100.0


def accel_rows(n: int = 200) -> list[tuple[float, float]]:
    """(time s, acceleration m/s^2) at 100 Hz, 2 s: enough for the Wk weighting."""
    return [(i / FS_HZ, round(0.1 * ((i % 7) - 3), 3)) for i in range(n)]


# ------------------------------------------------------------ byte-order mark, both users
def test_headerless_accel_log_with_bom_keeps_every_row(tmp_path):
    rows = accel_rows()
    p = tmp_path / "bom.csv"
    p.write_text("\n".join(f"{t:.3f},{a}" for t, a in rows) + "\n", encoding="utf-8-sig")
    assert p.read_bytes().startswith(b"\xef\xbb\xbf")
    log = read_accel_csv(p)
    assert log.time_s.size == len(rows)
    np.testing.assert_array_equal(log.time_s, [t for t, _ in rows])
    np.testing.assert_array_equal(log.accel_m_s2, [a for _, a in rows])
    assert log.fs_hz == pytest.approx(FS_HZ)


def test_headerless_road_with_bom_keeps_every_row(tmp_path):
    p = tmp_path / "road.csv"
    p.write_text("0.0,0.001\n0.5,-0.002\n1.0,0.003\n", encoding="utf-8-sig")
    road = MeasuredRoad.from_csv(p)
    np.testing.assert_array_equal(road.distances_m, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(road.elevations_m, [0.001, -0.002, 0.003])


def test_both_users_report_the_same_bad_line(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("\ufeff# c\nx,y\n\n0.0,0.0\n0.01,abc\n", encoding="utf-8")
    with pytest.raises(RoadError, match=r"bad.csv line 5: non-numeric cell 'abc' in column 2"):
        MeasuredRoad.from_csv(p)
    with pytest.raises(ComfortInputError, match=r"bad.csv: line 5: value 'abc' is not a number"):
        read_accel_csv(p)


# ------------------------------------------------------------------ the shared reader
def _csv(tmp_path, text: str, name: str = "t.csv", encoding: str = "utf-8"):
    p = tmp_path / name
    p.write_text(text, encoding=encoding)
    return p


def test_header_row(tmp_path):
    table = read_csv_table(_csv(tmp_path, "time_s, accel_m_s2\n0.0, 1.5\n0.5,-2\n"))
    assert table.names == ("time_s", "accel_m_s2")
    assert table.data.dtype == np.float64 and table.data.shape == (2, 2)
    np.testing.assert_array_equal(table.data, [[0.0, 1.5], [0.5, -2.0]])
    assert table.lines == (2, 3)


def test_no_header_whitespace_comments_and_blank_lines(tmp_path):
    p = _csv(tmp_path, "# run 3\n\n  # indented comment\n0\t1  2\n\n3 4 5\n# end\n")
    table = read_csv_table(p)
    assert table.names is None
    np.testing.assert_array_equal(table.data, [[0, 1, 2], [3, 4, 5]])
    assert table.lines == (4, 6)


def test_bom_is_not_data(tmp_path):
    headerless = read_csv_table(_csv(tmp_path, "0.25,1\n0.5,2\n", encoding="utf-8-sig"))
    assert headerless.names is None and headerless.data.shape == (2, 2)
    assert headerless.data[0, 0] == 0.25
    named = read_csv_table(_csv(tmp_path, "x,z\n0,1\n", "h.csv", encoding="utf-8-sig"))
    assert named.names == ("x", "z")


def test_crlf_line_numbers(tmp_path):
    p = tmp_path / "crlf.csv"
    p.write_bytes(b"a,b\r\n1,2\r\n\r\n3,x\r\n")
    with pytest.raises(CsvValueError, match=r"line 4: non-numeric cell 'x' in column 2$"):
        read_csv_table(p)


def test_bad_value_names_file_line_and_value(tmp_path):
    p = _csv(tmp_path, "t,a\n0,1\n# note\n1,0.0O1\n")
    with pytest.raises(CsvValueError) as exc:
        read_csv_table(p, columns=2)
    err = exc.value
    assert isinstance(err, CsvTableError) and isinstance(err, ValueError)
    assert str(err) == f"{p} line 4: non-numeric cell '0.0O1' in column 2"
    assert (err.path, err.line, err.value, err.column) == (str(p), 4, "0.0O1", 2)


def test_first_row_with_a_number_is_data_not_header(tmp_path):
    with pytest.raises(CsvValueError, match=r"line 1: non-numeric cell 'abc' in column 2"):
        read_csv_table(_csv(tmp_path, "0.0,abc\n1,2\n"))


def test_column_count(tmp_path):
    with pytest.raises(CsvColumnsError, match=r"t.csv line 3: expected 2 columns, got 3$") as exc:
        read_csv_table(_csv(tmp_path, "0,1\n2,3\n4,5,6\n"))
    assert (exc.value.line, exc.value.expected, exc.value.found) == (3, 2, 3)
    with pytest.raises(CsvColumnsError, match=r"line 1: expected 2 columns, got 3"):
        read_csv_table(_csv(tmp_path, "0,1,2\n"), columns=2)


def test_empty_and_header_only(tmp_path):
    empty = read_csv_table(_csv(tmp_path, "# nothing\n\n"), columns=2)
    assert empty.names is None and empty.data.shape == (0, 2) and empty.lines == ()
    assert read_csv_table(_csv(tmp_path, "")).data.shape == (0, 0)
    header = read_csv_table(_csv(tmp_path, "x,y,z\n"))
    assert header.names == ("x", "y", "z") and header.data.shape == (0, 3)


def test_nan_and_inf_parse_the_caller_checks_finiteness(tmp_path):
    table = read_csv_table(_csv(tmp_path, "0,nan\n1,-inf\n"))
    assert np.isnan(table.data[0, 1]) and table.data[1, 1] == -np.inf


def test_file_problems(tmp_path):
    with pytest.raises(CsvFileError, match=r"CSV file '.*nope.csv' not found$") as exc:
        read_csv_table(tmp_path / "nope.csv")
    assert exc.value.reason == "missing"
    with pytest.raises(CsvFileError, match=r"is a directory, not a file$") as exc:
        read_csv_table(tmp_path)
    assert exc.value.reason == "directory"
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(CsvFileError, match=r"bin.csv' is not a UTF-8 text file$") as exc:
        read_csv_table(p)
    assert exc.value.reason == "encoding" and "\n" not in str(exc.value)


def test_reader_imports_only_numpy_and_the_standard_library():
    """seat_common is the lowest layer: no rclpy, no sibling package (checked without
    importing anything new)."""
    import ast
    import sys

    import seat_common.csvtable as mod
    tree = ast.parse(open(mod.__file__, encoding="utf-8").read())
    tops = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
            for a in n.names}
    tops |= {n.module.split(".")[0] for n in ast.walk(tree)
             if isinstance(n, ast.ImportFrom) and n.module and n.level == 0}
    assert {m for m in tops if m not in sys.stdlib_module_names} == {"numpy"}
