"""The documentation describes the product: every relative link and every file path it names
resolves, the README's command table is the CLI's list of commands and each of them exists,
and no page reads like a log of how it was made (no dates of work, sittings, fresh-clone
ids, "today", helpers or agents). The checks are tested on pages made up here, with a
broken link and each word of a lab notebook in them, so a weak check fails too."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
#: the result tables are written by the benchmarks (with their date); their README is prose
RESULTS = sorted((ROOT / "benchmarks" / "results").glob("*.md"))
PROSE = [*DOCS, ROOT / "benchmarks" / "results" / "README.md"]
README_MAX_LINES = 150

_FENCE = re.compile(r"^\s*(```|~~~)")
_INLINE_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1")
#: [text](target "title") and ![alt](target); <target> allowed
_INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^\"']*[\"'])?\s*\)")
#: [label]: target
_REF_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)
_HTML_LINK = re.compile(r"""<(?:a|img|source)\b[^>]*?\b(?:href|src)\s*=\s*["']([^"']+)["']""",
                        re.I)
#: a file of the repository named in the text, in code or not: docs/x.md, tests/test_x.py,
#: seat_common/results.py (a package's module, inside its folder), seatstack/cli.py
_TOP = ("docs", "tests", "benchmarks", "tools", "ros2_ws", "road_profile", "seatstack",
        "seat_common", "seat_sim", "seat_control", "seat_hardware", "seat_study",
        "seat_analysis", "seat_telemetry")
_PATH = re.compile(r"(?<![\w./-])((?:%s)/[\w./-]*\w\.(?:md|py|yaml|json|png|svg|csv|xml|html))"
                   r"(?![\w/])" % "|".join(_TOP))

_HISTORY = [
    (re.compile(r"\bfc\d+\b", re.I), "a fresh-clone id"),
    (re.compile(r"\bfresh[- ]clones?\b", re.I), "a fresh clone"),
    # a session of work; not a POSIX session (the nodes' own sessions) nor a pytest one
    (re.compile(r"(?<!\bown\s)(?<!\bnew\s)(?<!\bprocess\s)(?<!\bpytest\s)\bsessions?\b"
                r"(?![- ](?:scoped|leader|id)\b)", re.I), "a sitting of work"),
    (re.compile(r"\btoday\b|\byesterday\b|\bthis (?:morning|afternoon|evening)\b", re.I),
     "a day of work"),
    (re.compile(r"\bhelpers?\b(?! (?:function|module|class|thread|script)s?\b)", re.I),
     "a helper (agent)"),
    (re.compile(r"\bagents?\b", re.I), "an agent"),
    (re.compile(r"\b(?:slow|fast|quiet|bad|good) day of\b|"
                r"\b(?:on|in|of) (?:a|the) (?:slow|fast|quiet) day\b", re.I), "a dated day"),
    (re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b"), "a date"),
    (re.compile(r"\bat [0-2]?\d:[0-5]\d\b"), "a time of day"),
    (re.compile(r"\bwe (?:tried|found|noticed|saw|ran)\b", re.I), "a narrative"),
    (re.compile(r"\bissues? \d+\b", re.I), "an issue number"),
]
#: looked for with inline code kept: a hash is usually in backticks
_HISTORY_IN_CODE = [
    (re.compile(r"\bcommits?\s+`?[0-9a-f]{7,40}\b|\(`?[0-9a-f]{7,12}`?\)", re.I),
     "a commit of the history"),
]


def _prose(text: str, *, inline_code: bool = False) -> str:
    """The text without fenced code blocks (a command line is not prose), and without
    inline code spans unless ``inline_code``; lines keep their numbers."""
    out, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            out.append("")
            continue
        if fenced:
            out.append("")
        else:
            out.append(line if inline_code else _INLINE_CODE.sub("``", line))
    return "\n".join(out)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    h = _INLINE_CODE.sub(lambda m: m.group(0).strip("`"), heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", h).replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$",
                                                   _prose(page.read_text("utf-8"),
                                                          inline_code=True), re.M)}


def link_targets(text: str) -> list[str]:
    """Every link target of a Markdown page outside code: inline, reference and HTML."""
    t = _prose(text)
    return [*_INLINE_LINK.findall(t), *_REF_LINK.findall(t), *_HTML_LINK.findall(t)]


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The relative links of ``page`` that name no file of ``root`` or no heading of it."""
    bad = []
    for target in link_targets(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("//"):
            continue                                 # a URL (http:, mailto:, ...)
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page.resolve()
        if not dest.exists() or not dest.is_relative_to(root.resolve()):
            bad.append(target)
        elif anchor and dest.suffix == ".md" and anchor.lower() not in _anchors(dest):
            bad.append(target)
    return bad


def missing_paths(page: Path, root: Path = ROOT) -> list[str]:
    """The repository files that ``page`` names (``docs/x.md``, ``tests/test_x.py``, a
    package's ``seat_sim/model.py``) and that do not exist."""
    bad = []
    for p in _PATH.findall(_prose(page.read_text(encoding="utf-8"), inline_code=True)):
        top = p.split("/", 1)[0]
        if not any(c.exists() for c in (root / p, root / top / p,
                                        root / "ros2_ws" / "src" / "seatstack" / p)):
            bad.append(p)
    return bad


def history(text: str) -> list[str]:
    """What in ``text`` (outside code) reads like a lab notebook."""
    t, c = (re.sub(r"[ \t]*\n[ \t]*|[ \t]+", " ", s)      # one line: a phrase may wrap
            for s in (_prose(text), _prose(text, inline_code=True)))
    return [*(f"{what}: {m.group(0)!r}" for rx, what in _HISTORY for m in rx.finditer(t)),
            *(f"{what}: {m.group(0)!r}" for rx, what in _HISTORY_IN_CODE
              for m in rx.finditer(c))]


def code_blocks(text: str) -> list[str]:
    """The fenced code blocks of a Markdown page."""
    out, cur = [], None
    for line in text.splitlines():
        if _FENCE.match(line):
            if cur is None:
                cur = []
            else:
                out.append("\n".join(cur))
                cur = None
        elif cur is not None:
            cur.append(line)
    return out


#: what a sample output must not show: an error, a traceback
_ERROR_LINE = re.compile(r"^.*(?:\bERROR\b|^Traceback \(most recent call last\)).*$", re.M)


def error_lines(text: str) -> list[str]:
    """The lines of a page's fenced code blocks that show an error."""
    return [m.group(0) for b in code_blocks(text) for m in _ERROR_LINE.finditer(b)]


def _ids(p: Path) -> str:
    return str(p.relative_to(ROOT))


# ---- the checks on the real pages ---------------------------------------------------------

@pytest.mark.parametrize("page", [*DOCS, *RESULTS], ids=_ids)
def test_every_relative_link_resolves(page):
    bad = broken_links(page)
    hint = ("; a file of benchmarks/results/ is written by its benchmark (the command is in "
            "benchmarks/results/README.md)" if any("results/" in b for b in bad) else "")
    assert not bad, f"{_ids(page)}: links that do not resolve: {bad}{hint}"


@pytest.mark.parametrize("page", DOCS, ids=_ids)
def test_every_file_a_page_names_exists(page):
    bad = missing_paths(page)
    hint = ("; a file of benchmarks/results/ is written by its benchmark (the command is in "
            "benchmarks/results/README.md)" if any("results/" in b for b in bad) else "")
    assert not bad, f"{_ids(page)}: files named that do not exist: {bad}{hint}"


@pytest.mark.parametrize("page", PROSE, ids=_ids)
def test_no_page_reads_like_a_lab_notebook(page):
    found = history(page.read_text(encoding="utf-8"))
    assert not found, f"{_ids(page)}: {found[:8]}"


def test_the_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES})"


def test_every_results_table_is_described_in_the_results_readme():
    text = (ROOT / "benchmarks" / "results" / "README.md").read_text(encoding="utf-8")
    missing = [p.stem for p in RESULTS if p.name != "README.md" and p.stem not in text]
    assert not missing, f"benchmarks/results/README.md does not describe {missing}"


def _results_linked(page: Path) -> list[str]:
    """The stems of the benchmarks/results/ files that ``page`` links to."""
    return [Path(t.partition("#")[0]).stem for t in link_targets(page.read_text("utf-8"))
            if "benchmarks/results/" in t and not t.endswith(("/", "README.md"))]


def test_every_results_file_the_docs_link_is_described_in_the_results_readme():
    text = (ROOT / "benchmarks" / "results" / "README.md").read_text(encoding="utf-8")
    linked = sorted({s for page in DOCS for s in _results_linked(page)})
    assert linked, "no page links a file of benchmarks/results/"
    missing = [s for s in linked if s not in text]
    assert not missing, f"linked, but benchmarks/results/README.md has no command for {missing}"


def test_performance_page_points_to_every_results_table():
    text = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    missing = [p.name for p in RESULTS if p.name != "README.md" and p.stem not in text]
    assert not missing, f"docs/performance.md neither links nor names {missing}"


def test_the_readme_samples_show_no_error():
    bad = error_lines(README.read_text(encoding="utf-8"))
    assert not bad, f"README.md: a sample shows an error: {bad[:3]}"


def readme_commands(text: str) -> list[list[str]]:
    """The commands of a README's command table: its rows whose first cell is
    ``seatstack NAME ...`` in backticks; a lower-case word after NAME is a subcommand, and
    ``a/b/c`` three of them (``bag info/recover/play`` gives three commands)."""
    cmds = []
    for line in text.splitlines():
        m = re.match(r"\|\s*`seatstack ([a-z][a-z-]*)(?: ([a-z][a-z-]*(?:/[a-z][a-z-]*)*)"
                     r"(?=[ `]))?", line)
        if m:
            subs = m.group(2).split("/") if m.group(2) else [None]
            cmds += [[m.group(1), *([s] if s else [])] for s in subs]
    return cmds


def _readme_commands() -> list[list[str]]:
    return readme_commands(README.read_text(encoding="utf-8"))


def _cli_commands() -> set[str]:
    import argparse

    from seatstack.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


def test_the_readme_table_is_every_command_of_the_cli():
    assert {c[0] for c in _readme_commands()} == _cli_commands()


@pytest.mark.parametrize("cmd", _readme_commands(), ids=" ".join)
def test_every_command_of_the_readme_exists(cmd, capsys):
    from seatstack.cli import main
    with pytest.raises(SystemExit) as e:
        main([*cmd, "--help"])
    out = capsys.readouterr()
    assert e.value.code == 0, out.err
    assert out.out.startswith(f"usage: seatstack {cmd[0]} "), out.out[:200]


# ---- the checks themselves, on pages made up here -----------------------------------------

def test_a_broken_link_or_anchor_is_found(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## Two words\n", encoding="utf-8")
    page = tmp_path / "README.md"
    page.write_text(
        "# Top\n\n[ok](docs/a.md) [ok too](docs/a.md#two-words) ![img](docs/a.md) "
        "[url](https://example.org/x) [here](#top) [titled](docs/a.md \"A\")\n"
        "[gone](docs/missing.md) ![gone img](docs/none.png) [bad anchor](docs/a.md#nowhere)\n"
        "[outside](../../etc/passwd) [here, wrong](#bottom)\n\n"
        "[ref]: docs/ref_missing.md\n<img src=\"docs/html_missing.svg\">\n"
        "`[in code](docs/code.md)`\n\n```\n[fenced](docs/fenced.md)\n```\n",
        encoding="utf-8")
    assert sorted(broken_links(page, tmp_path)) == sorted([
        "docs/missing.md", "docs/none.png", "docs/a.md#nowhere", "../../etc/passwd",
        "#bottom", "docs/ref_missing.md", "docs/html_missing.svg"])


def test_a_named_file_that_does_not_exist_is_found(tmp_path):
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_a.py").write_text("", encoding="utf-8")
    (tmp_path / "seat_sim" / "seat_sim").mkdir(parents=True)
    (tmp_path / "seat_sim" / "seat_sim" / "model.py").write_text("", encoding="utf-8")
    page = tmp_path / "x.md"
    page.write_text("`tests/test_a.py`, seat_sim/model.py and `tests/test_gone.py`, "
                    "docs/gone.md; a URL https://h/tests/test_url.py is not ours\n",
                    encoding="utf-8")
    assert missing_paths(page, tmp_path) == ["tests/test_gone.py", "docs/gone.md"]


def test_the_command_table_is_read_with_its_subcommands():
    table = ("| command | what |\n|---|---|\n| `seatstack run` | a drive |\n"
             "| `seatstack bag info/recover/play DIR` | bags |\n"
             "| `seatstack lifecycle NODE [TRANSITION]` | states |\n"
             "| `seatstack comfort FILE.csv` | metrics |\n| `seatstack param get` | one |\n"
             "not a row: `seatstack top`\n")
    assert readme_commands(table) == [["run"], ["bag", "info"], ["bag", "recover"],
                                      ["bag", "play"], ["lifecycle"], ["comfort"],
                                      ["param", "get"]]


def test_an_error_in_a_sample_is_found():
    page = ("text about ERROR handling\n```\nstatus: ok\n[ERROR] [seat_sim]: gone\n```\n"
            "```\nTraceback (most recent call last):\n```\n```\nall fine\n```\n")
    assert error_lines(page) == ["[ERROR] [seat_sim]: gone", "Traceback (most recent call last):"]


@pytest.mark.parametrize("line", [
    "This sample is `make run` on a fresh clone at 20:05.", "As fc12 showed,",
    "The numbers are from core commit `542a1b7`.", "since commit d8402f6 the guard",
    "of the two (a7c086f):",
    "New this session: the bridge.", "Session 9 bounded the catch-up.", "it works today",
    "with two helper agents' tests beside it", "a review helper read the code",
    "On a slow day of the same VM", "measured on 2026-12-18", "We tried a UDP profile",
    "the targets of issue 10",
])
def test_each_word_of_a_lab_notebook_is_found(line):
    assert history(line), line


@pytest.mark.parametrize("line", [
    "The nodes run in their own sessions, so a signal to the group misses them.",
    "its nodes run in their own\n   sessions, so a second SIGINT",
    "a session-scoped fixture", "one pytest session", "a helper function",
    "`seatstack run --date 2026-12-18`", "```\nmeasured 2026-12-18 today\n```",
    "the day's exposure A(8)", "a 12:1 ratio", "every commit of the branch",
    "the CRC (`crc32`) of a frame", "```\ngit show 542a1b7\n```",
])
def test_product_prose_is_not_taken_for_a_lab_notebook(line):
    assert not history(line), history(line)
