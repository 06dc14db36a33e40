"""Benchmark results as files (no rclpy): each benchmark writes its figures to
``benchmarks/results/<name>.json`` (commit, machine, date, command, figures) and a short
Markdown table beside it, ``<name>.md``, which the docs link to.

A run overwrites the previous files of the same name: git keeps the history, the working
tree the current figures.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shlex
import socket
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

__all__ = ["DEFAULT_RESULTS_DIR", "machine", "commit", "write_results", "markdown_table"]

#: Where the files go unless told otherwise (relative to the working directory: the repo).
DEFAULT_RESULTS_DIR = Path("benchmarks") / "results"


def _load() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


#: the 1-minute load average when the benchmark started (this module is imported at its start)
_LOAD_AT_START = _load()


def machine() -> dict:
    """What the figures were measured on: host, CPUs, CPU model, kernel, Python, and the
    1-minute load average when the benchmark started (``load_1min_at_start``: other work on
    the machine; near or above the CPU count, the timing figures are a busy day's) and when
    the results were written (``load_1min``, the benchmark's own load included)."""
    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"hostname": socket.gethostname(), "cpus": os.cpu_count(), "cpu_model": model,
            "kernel": platform.release(), "python": platform.python_version(),
            "load_1min_at_start": _LOAD_AT_START, "load_1min": _load()}


def commit(cwd: str | os.PathLike | None = None) -> str:
    """The git commit of the working tree (``-dirty`` if it has changes), or ``unknown``."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=cwd,
                             capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=cwd, capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _cell(v) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def markdown_table(rows: Sequence[Mapping], columns: Sequence[str] | None = None) -> str:
    """A Markdown table of ``rows`` (dicts), columns in the first row's order by default."""
    if not rows:
        return ""
    cols = list(columns or rows[0].keys())
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(_cell(r.get(c, "")) for c in cols) + " |")
    return "\n".join(out)


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if hasattr(v, "item") and callable(v.item):          # numpy scalars
        return _jsonable(v.item())
    return v


def write_results(name: str, figures: Mapping, rows: Sequence[Mapping] = (), *,
                  title: str | None = None, notes: str = "", columns=None,
                  out_dir: str | os.PathLike | None = None,
                  argv: Sequence[str] | None = None,
                  commit_id: str | None = None) -> tuple[Path, Path]:
    """Write ``<out_dir>/<name>.json`` and ``<name>.md``; returns both paths.

    ``figures``: everything measured (JSON-able; NaN/inf become null); ``rows``: the table
    of the Markdown file (dicts, one per row); ``title``: its heading (default ``name``);
    ``notes``: a paragraph under the table (what the figures mean); ``argv``: the command
    that produced them (default ``sys.argv``); ``commit_id``: default :func:`commit`.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"results name must be a plain file stem, got {name!r}")
    d = Path(out_dir) if out_dir is not None else DEFAULT_RESULTS_DIR
    d.mkdir(parents=True, exist_ok=True)
    cmd = " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv))
    meta = {"benchmark": name, "command": cmd,
            "commit": commit() if commit_id is None else commit_id,
            "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "machine": machine()}
    js = d / f"{name}.json"
    js.write_text(json.dumps({**meta, "figures": _jsonable(figures)}, indent=1) + "\n",
                  encoding="utf-8")
    m = meta["machine"]
    load_txt = ("" if m.get("load_1min_at_start") is None
                else f"; load average {m['load_1min_at_start']} at the start")
    lines = [f"# {title or name}", "",
             f"`{cmd}` at commit `{meta['commit']}`, {meta['date']}, on {m['hostname']} "
             f"({m['cpus']} CPUs{', ' + m['cpu_model'] if m['cpu_model'] else ''}"
             f"{load_txt}). "
             f"Every figure: [{js.name}]({js.name}).", ""]
    table = markdown_table(rows, columns)
    if table:
        lines += [table, ""]
    if notes:
        lines += [notes.strip(), ""]
    md = d / f"{name}.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return js, md
