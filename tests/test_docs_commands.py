"""The commands and Python examples of the docs run as written (issue 17).

Which files: ``README.md``, every ``docs/**/*.md`` and every folder's ``README.md``
(``firmware/app``, ``firmware/m4``, ``hil``, ...; hidden and build folders excluded).

Which blocks: every fenced block (```` ``` ```` or ``~~~``) whose info string starts with

* ``sh``, ``bash`` or ``shell``: a bash script, run as a whole under ``set -e -o
  pipefail``. Every line is shell: ``#`` starts a comment (a whole line or after a
  command), a line ending in ``\\`` continues on the next. Prompts do not belong here.
* ``console``: a transcript. Lines starting with ``$ `` are commands (the prompt is
  stripped); a command ending in ``\\`` continues on the next line (a leading ``> `` is
  stripped there); every other line is the command's output, shown for the reader and
  neither run nor compared (so ``# ...`` lines without a prompt are text too).
* ``python`` (``py``): a script, run with the venv's python; if any line starts with
  ``>>>`` (or the language is ``pycon``) the block is a doctest instead, run with
  ``python -m doctest -o ELLIPSIS -o NORMALIZE_WHITESPACE`` (outputs are compared).

Blocks in other languages (``toml``, ``c``, ``text``, none) are not commands; the
summary counts them.

Where and how a block runs (the docs' convention, README's "Commands in these docs"):
from the repository root with the venv activated. Here: in a fresh temporary folder that
stands in for the repository root (a symlink to each top-level entry git tracks, and a
``.venv/bin/activate`` that activates the venv running this test; nothing else of the
venv, so a ``make`` target run there cannot reinstall into it), so repo-relative paths (``hil/``,
``firmware/``, ``tests/``) resolve while what a command writes at the top (``study/``,
``flight.gif``) lands in the temporary folder (writes into a linked folder, such as
``firmware/m4/build``, reach the checkout). Environment: the venv's ``bin`` first on PATH
and ``VIRTUAL_ENV`` set (what ``. .venv/bin/activate`` does), no ``PYTHONPATH`` (the
installed package runs, never the sources), ``REPO`` = the checkout's path,
``MPLBACKEND=Agg``, stdin empty. Whatever a block leaves running (a server started with
``&``) is killed when the block ends. Each block has a time limit: 60 s unless a marker
says otherwise (shorten a long run with ``replace`` first: CI's budget is tight).

A block fails the test on a non-zero exit, a time-out or a stale marker; the message
gives the block's file and line, the line of the failing command when known (from
bash's ``$LINENO``, python's traceback or doctest's report) and the end of the output.

Markers: HTML comments (invisible on GitHub) on the lines right above the opening fence
(blank lines between are allowed), one directive each, written where the reader sees
what the test changes:

* ``<!-- docs-test: skip: REASON -->``: not run; reported as skipped with REASON (a
  radio, a Crazyflie, a crazyflie-firmware checkout, a Dask scheduler, or a command that
  runs the test suite itself or takes minutes).
* ``<!-- docs-test: replace "OLD" "NEW" -->``: every OLD in the block becomes NEW before
  it runs (a short form of a long run, e.g. ``"--flights 100" "--flights 1"``).
* ``<!-- docs-test: omit "TEXT": REASON -->``: each command containing TEXT (with its
  continuation lines) is left out; the rest of the block runs.
* ``<!-- docs-test: requires PROGRAM ... -->``: skipped when a program is not on PATH.
* ``<!-- docs-test: timeout SECONDS -->``: another time limit.

A replace or omit that matches nothing fails (the block changed, the marker did not);
an unknown directive, or a marker not attached to a block, fails ``test_markers``.
``test_convention`` keeps the docs on the convention: no ``PYTHONPATH=`` unless the
paragraph or block says ``make inplace``, no ``.venv/bin/...`` outside the paragraph that
explains activation, and no ``$ `` prompts in ``sh`` blocks. ``test_summary`` prints how
many blocks ran and how many were skipped, and why (always printed; also ``-rs``).
"""

from __future__ import annotations

import re
import time
from collections import Counter

import pytest

from docs_blocks import REPO, Block, all_blocks, build_script, doc_files, parse_file, run_block

BLOCKS = all_blocks()
COMMAND_BLOCKS = [b for b in BLOCKS if b.kind is not None]
_OUTCOMES: dict[str, tuple[str, float]] = {}  # id -> (outcome, seconds), this session


def _tail(text: str, n: int = 60) -> str:
    lines = text.rstrip().splitlines()
    cut = len(lines) - n
    return (f"[... {cut} lines]\n" if cut > 0 else "") + "\n".join(lines[-n:])


@pytest.mark.parametrize("block", COMMAND_BLOCKS, ids=[b.id for b in COMMAND_BLOCKS])
def test_block(block: Block) -> None:
    reason = block.skip_reason()
    if reason is not None:
        _OUTCOMES[block.id] = ("skipped", 0.0)
        pytest.skip(f"{block.id}: {reason}")
    t0 = time.perf_counter()
    result = run_block(block)
    seconds = time.perf_counter() - t0
    ok = result.returncode == 0
    _OUTCOMES[block.id] = ("passed" if ok else "failed", seconds)
    if ok:
        return
    what = f"timed out after {block.timeout_s:g} s"
    if result.returncode is not None:
        what = f"exited with {result.returncode}"
    where = f", failing command at {block.path}:{result.failed_line}" if result.failed_line else ""
    lines = block.lines
    pytest.fail(
        f"{block.path}:{block.line}: {block.lang} block {what}{where}\n"
        f"--- block as run (markers applied)\n{build_script(block)[0].rstrip()}\n"
        f"--- output\n{_tail(result.output)}\n--- block as written ({len(lines)} lines)\n"
        + "\n".join(lines),
        pytrace=False,
    )


def test_markers() -> None:
    """Every docs-test marker parses and is attached to a command block."""
    problems = []
    for path in doc_files():
        blocks, stray = parse_file(path)
        rel = path.relative_to(REPO).as_posix()
        problems += [f"{rel}:{n}: docs-test marker not directly above a block" for n in stray]
        for b in blocks:
            problems += [f"{b.id}: {e}" for e in b.errors]
            marked = b.skip or b.replaces or b.omits or b.requires
            if marked and b.kind is None:
                problems.append(f"{b.id}: docs-test marker on a {b.lang or 'plain'} block")
    assert not problems, "\n".join(problems)


_PYTHONPATH = re.compile(r"PYTHONPATH=")
_VENV_BIN = re.compile(r"\.venv/bin/(?!activate)")


def _paragraphs(lines: list[str]) -> list[tuple[int, str]]:
    """(first line, text) of each prose paragraph or list item; fenced blocks left out."""
    out: list[tuple[int, str]] = []
    fence = None
    start, buf = 0, []

    def flush() -> None:
        if buf:
            out.append((start, " ".join(buf)))
        buf.clear()

    for n, ln in enumerate(lines, start=1):
        if fence is not None:
            if re.match(rf"^\s*{re.escape(fence[0])}{{{len(fence)},}}\s*$", ln):
                fence = None
            continue
        if m := re.match(r"^\s*(`{3,}|~{3,})", ln):
            fence = m[1]
            flush()
        elif not ln.strip():
            flush()
        else:
            if re.match(r"^\s*([*+-]|\d+[.)])\s", ln):  # a list item starts a new one
                flush()
            if not buf:
                start = n
            buf.append(ln)
    flush()
    return out


def test_convention() -> None:
    """The docs follow README's convention: the installed package in the activated venv."""
    problems = []
    for path in doc_files():
        rel = path.relative_to(REPO).as_posix()
        for n, text in _paragraphs(path.read_text(encoding="utf-8").splitlines()):
            if _PYTHONPATH.search(text) and "make inplace" not in text:
                problems.append(
                    f"{rel}:{n}: PYTHONPATH= runs the sources, which need `make inplace`: "
                    "use the installed package (activated venv), or say `make inplace` here"
                )
            if _VENV_BIN.search(text) and "activat" not in text:
                problems.append(
                    f"{rel}:{n}: `.venv/bin/...`: the docs' commands assume the activated "
                    "venv (`safeyaw`, `python`, `pytest`)"
                )
    for b in COMMAND_BLOCKS:
        body = "\n".join(b.lines)
        if b.skip is None and _PYTHONPATH.search(body) and "make inplace" not in body:
            problems.append(f"{b.id}: a PYTHONPATH= command in a block that runs")
        if _VENV_BIN.search(body):
            problems.append(f"{b.id}: `.venv/bin/...` in a block (the venv is activated)")
        if b.kind == "shell" and any(ln.startswith("$ ") for ln in b.lines):
            problems.append(f"{b.id}: `$ ` prompt in a {b.lang} block (use ```console)")
    assert not problems, "\n".join(problems)


def test_readme_starts_with_setup() -> None:
    """README's first 40 lines: the two set-up commands and the convention."""
    head = "\n".join((REPO / "README.md").read_text(encoding="utf-8").splitlines()[:40])
    for needed in ("make demo", "make test", ". .venv/bin/activate"):
        assert needed in head, f"README.md's first 40 lines lack {needed!r}"


def test_summary(capsys: pytest.CaptureFixture[str]) -> None:
    """Print how many command blocks ran and were skipped, and why (runs last)."""
    files = doc_files()
    skipped = [(b, b.skip_reason()) for b in COMMAND_BLOCKS if b.skip_reason() is not None]
    to_run = [b for b in COMMAND_BLOCKS if b.skip_reason() is None]
    omitted = [note for b in to_run for note in build_script(b)[1]]
    replaced = sum(len(b.replaces) for b in to_run)
    ran = {i: o for i, o in _OUTCOMES.items() if o[0] != "skipped"}
    counts = Counter(o for o, _ in ran.values())
    other = Counter(b.lang or "(none)" for b in BLOCKS if b.kind is None)
    lines = [
        "",
        f"docs commands: {len(COMMAND_BLOCKS)} command blocks in {len(files)} files "
        f"({', '.join(p.relative_to(REPO).as_posix() for p in files)})",
        f"  to run {len(to_run)} ({replaced} replace markers), skipped {len(skipped)}; "
        f"this session ran {len(ran)}: {counts['passed']} passed, {counts['failed']} failed, "
        f"{sum(s for _, s in ran.values()):.1f} s",
    ]
    lines += [f"  skipped {b.id}: {reason}" for b, reason in skipped]
    lines += [f"  {note}" for note in omitted]
    lines += [f"  ran {i}: {o} in {s:.1f} s" for i, (o, s) in ran.items()]
    if other:
        lines.append(
            "  not command blocks: " + ", ".join(f"{k} {v}" for k, v in sorted(other.items()))
        )
    with capsys.disabled():
        print("\n".join(lines))
    assert COMMAND_BLOCKS, "no command blocks found"
    assert (REPO / "README.md") in files
