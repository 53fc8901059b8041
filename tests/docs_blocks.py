"""Fenced code blocks of the docs, their ``docs-test`` markers, and how each block is run.

Used by ``tests/test_docs_commands.py``, whose docstring states the rules; this module
implements them: :func:`doc_files` (which files), :func:`parse_file` (the blocks and
their markers), :func:`build_script` (what runs) and :func:`run_block` (where and how).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

SHELL_LANGS = {"sh", "bash", "shell"}
CONSOLE_LANGS = {"console", "shell-session"}
PYTHON_LANGS = {"python", "py", "python3", "pycon"}
DEFAULT_TIMEOUT_S = 60.0  # a block that needs longer is marked: shorten it, or a timeout
# Folders never searched for README.md files (build output, venvs, caches).
_PRUNE = {"build", "node_modules", "__pycache__"}

_FENCE = re.compile(r"^(?P<indent> *)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")
_MARKER = re.compile(r"^\s*<!--\s*docs-test:\s*(?P<body>.*?)\s*-->\s*$")
_MARKER_ANYWHERE = re.compile(r"^\s*<!--\s*docs-test")  # a comment line, not inline code
_QUOTED = r'"((?:[^"\\]|\\.)*)"'
_REPLACE = re.compile(rf"^replace\s+{_QUOTED}\s+{_QUOTED}$")
_OMIT = re.compile(rf"^omit\s+{_QUOTED}\s*:\s*(?P<reason>\S.*)$")
_SKIP = re.compile(r"^skip\s*:\s*(?P<reason>\S.*)$")
_REQUIRES = re.compile(r"^requires\s+(?P<programs>\S.*)$")
_TIMEOUT = re.compile(r"^timeout\s+(?P<seconds>\d+(?:\.\d*)?)$")


def _unquote(s: str) -> str:
    return re.sub(r"\\(.)", r"\1", s)


@dataclass
class Block:
    """One fenced block: ``path`` relative to the repo, ``line`` of its opening fence
    (1-based), ``lang`` (first word of the info string, lower case, "" if none), its
    ``lines`` (indentation of the fence removed) and the parsed markers."""

    path: str
    line: int
    lang: str
    lines: list[str]
    skip: str | None = None
    replaces: list[tuple[str, str]] = field(default_factory=list)
    omits: list[tuple[str, str]] = field(default_factory=list)
    requires: list[str] = field(default_factory=list)
    timeout_s: float = DEFAULT_TIMEOUT_S
    errors: list[str] = field(default_factory=list)

    @property
    def id(self) -> str:
        return f"{self.path}:{self.line}"

    @property
    def kind(self) -> str | None:
        """The block's kind: shell, console, python, doctest, or None (not a command block)."""
        if self.lang in SHELL_LANGS:
            return "shell"
        if self.lang in CONSOLE_LANGS:
            return "console"
        if self.lang in PYTHON_LANGS:
            doctest = any(ln.lstrip().startswith(">>>") for ln in self.lines)
            return "doctest" if doctest or self.lang == "pycon" else "python"
        return None

    def skip_reason(self) -> str | None:
        """Why the block is not run (a ``skip`` marker or a missing program), else None."""
        if self.skip is not None:
            return self.skip
        missing = [p for p in self.requires if shutil.which(p) is None]
        if missing:
            return "needs " + ", ".join(missing) + " (not on PATH)"
        return None


def doc_files(repo: Path = REPO) -> list[Path]:
    """README.md, every ``docs/**/*.md`` and every folder's README.md (not in hidden or
    build folders), sorted, without duplicates."""
    files = [repo / "README.md"]
    docs = repo / "docs"
    if docs.is_dir():
        files += sorted(docs.rglob("*.md"))
    for dirpath, dirnames, filenames in os.walk(repo):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in _PRUNE)
        if "README.md" in filenames and Path(dirpath) != repo:
            files.append(Path(dirpath) / "README.md")
    seen: set[Path] = set()
    out = []
    for f in files:
        if f.is_file() and f not in seen:
            seen.add(f)
            out.append(f)
    return out


def _parse_marker(block: Block, body: str) -> None:
    if m := _SKIP.match(body):
        block.skip = m["reason"]
    elif m := _REPLACE.match(body):
        block.replaces.append((_unquote(m[1]), _unquote(m[2])))
    elif m := _OMIT.match(body):
        block.omits.append((_unquote(m[1]), m["reason"]))
    elif m := _REQUIRES.match(body):
        block.requires += shlex.split(m["programs"])
    elif m := _TIMEOUT.match(body):
        block.timeout_s = float(m["seconds"])
    else:
        block.errors.append(f"unknown docs-test marker {body!r}")


def parse_file(path: Path, repo: Path = REPO) -> tuple[list[Block], list[int]]:
    """The fenced blocks of ``path`` with their markers, and the line numbers of
    ``docs-test`` comments that belong to no block (a stale or misplaced marker)."""
    text = path.read_text(encoding="utf-8").splitlines()
    rel = path.relative_to(repo).as_posix()
    blocks: list[Block] = []
    used: set[int] = set()
    i = 0
    while i < len(text):
        m = _FENCE.match(text[i])
        if not m:
            i += 1
            continue
        indent, fence = len(m["indent"]), m["fence"]
        info = m["info"].strip()
        lang = info.split()[0].lower().strip("{}.") if info else ""
        close = re.compile(rf"^ *{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        j = i + 1
        while j < len(text) and not close.match(text[j]):
            j += 1
        lines = [
            ln[indent:] if ln[:indent].strip() == "" else ln.lstrip() for ln in text[i + 1 : j]
        ]
        block = Block(rel, i + 1, lang, lines)
        k = i - 1  # markers: the comment lines right above the fence (blank lines allowed)
        while k >= 0 and (text[k].strip() == "" or _MARKER.match(text[k])):
            if mk := _MARKER.match(text[k]):
                used.add(k + 1)
                _parse_marker(block, mk["body"])
            k -= 1
        block.replaces.reverse()
        block.omits.reverse()
        blocks.append(block)
        i = j + 1
    stray = [
        n + 1 for n, ln in enumerate(text) if _MARKER_ANYWHERE.search(ln) and n + 1 not in used
    ]
    return blocks, stray


def all_blocks(repo: Path = REPO) -> list[Block]:
    return [b for f in doc_files(repo) for b in parse_file(f, repo)[0]]


def _commands(lines: list[str], is_command) -> list[list[int]]:
    """Indices of the lines of each command: a command line plus its continuation lines
    (the previous line ends with a backslash)."""
    groups: list[list[int]] = []
    cont = False
    for n, ln in enumerate(lines):
        if cont:
            groups[-1].append(n)
        elif is_command(ln):
            groups.append([n])
        else:
            continue
        cont = ln.rstrip().endswith("\\")
    return groups


def build_script(block: Block) -> tuple[str, list[str], list[str]]:
    """``(script, notes, errors)``: the text that runs (one script line per block line, so
    line numbers map back), notes on omitted lines, and errors of stale markers."""
    kind = block.kind
    lines = list(block.lines)
    notes: list[str] = []
    errors: list[str] = []
    if kind == "console":
        keep = [False] * len(lines)
        for group in _commands(lines, lambda ln: ln == "$" or ln.startswith("$ ")):
            for pos, n in enumerate(group):
                ln = lines[n]
                if pos == 0:
                    lines[n] = ln[2:]
                elif ln.startswith("> "):
                    lines[n] = ln[2:]
                keep[n] = True
        lines = [ln if k else "" for ln, k in zip(lines, keep, strict=True)]
    for text, reason in block.omits:
        hit = False
        groups = _commands(lines, lambda ln: ln.strip() != "")
        for group in groups:
            if any(text in lines[n] for n in group):
                hit = True
                notes.append(f"{block.path}:{block.line + 1 + group[0]}: omitted ({reason})")
                for n in group:
                    lines[n] = ""
        if not hit:
            errors.append(f'marker omit "{text}" matches no line of the block (stale marker?)')
    for old, new in block.replaces:
        if "\n" in old or "\n" in new:
            errors.append(f"marker replace {old!r}: no newlines allowed")
            continue
        if not any(old in ln for ln in lines):
            errors.append(f'marker replace "{old}" matches nothing in the block (stale marker?)')
        lines = [ln.replace(old, new) for ln in lines]
    return "\n".join(lines) + "\n", notes, errors


def _farm(dest: Path, repo: Path) -> None:
    """Make ``dest`` stand in for the repository root: a symlink to each top-level entry
    git tracks (every non-hidden entry without git), and ``.venv/bin/activate`` only,
    which activates the venv running the test."""
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), "ls-files", "-z"],
            capture_output=True,
            check=True,
        ).stdout.decode()
        names = {p.split("/", 1)[0] for p in out.split("\0") if p}
    except (OSError, subprocess.CalledProcessError):
        names = {p.name for p in repo.iterdir() if not p.name.startswith(".")}
    for name in sorted(names - {".venv"}):
        if (repo / name).exists():
            (dest / name).symlink_to(repo / name)
    # Not a link to the venv: a make target run here (make demo) would reinstall the
    # package through the temporary path and leave it in the venv's script shebangs.
    activate = dest / ".venv" / "bin" / "activate"
    activate.parent.mkdir(parents=True)
    real = Path(sys.prefix) / "bin" / "activate"
    bindir = shlex.quote(os.path.dirname(os.path.abspath(sys.executable)))
    activate.write_text(
        "# the docs test's stand-in: activates the venv running the test\n"
        + (f". {shlex.quote(str(real))}\n" if real.is_file() else "")
        + f'export VIRTUAL_ENV={shlex.quote(sys.prefix)} PATH={bindir}:"$PATH"\n'
    )


def block_env(repo: Path = REPO) -> dict[str, str]:
    """The environment of a block: the running venv first on PATH (as after
    ``. .venv/bin/activate``), no PYTHONPATH, ``REPO`` = the checkout, Agg plots."""
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "PYTHONHOME"}}
    bindir = os.path.dirname(os.path.abspath(sys.executable))
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    env["VIRTUAL_ENV"] = sys.prefix
    env["REPO"] = str(repo)
    env["MPLBACKEND"] = "Agg"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Result:
    returncode: int | None  # None: timed out
    output: str
    failed_line: int | None  # line in the doc file of the failing command, if known
    notes: list[str]


_ERR_TRAP = "__docs_test_failed_at_line__"
_PY_FILE = "docs_test_block.py"
_DOCTEST_FILE = "docs_test_block.txt"


def run_block(block: Block, repo: Path = REPO) -> Result:
    """Run one block in a fresh temporary folder (see :func:`_farm`); kill what it leaves
    running. Shell and console blocks run under ``bash -e -o pipefail``; python blocks as
    a script with the venv's python; ``>>>`` blocks with ``python -m doctest``."""
    script, notes, errors = build_script(block)
    if errors or block.errors:
        return Result(1, "\n".join(block.errors + errors), None, notes)
    kind = block.kind
    with tempfile.TemporaryDirectory(prefix="docs-test-") as tmp:
        cwd = Path(tmp) / "repo"
        cwd.mkdir()
        _farm(cwd, repo)
        log = Path(tmp) / "output.txt"
        if kind in ("shell", "console"):
            file = Path(tmp) / "block.sh"
            # One preamble line, so script line n + 1 is block line n.
            pre = f"set -eo pipefail; trap 'echo \"{_ERR_TRAP} $LINENO (exit $?)\" >&2' ERR\n"
            file.write_text(pre + script)
            cmd = ["bash", str(file)]
        elif kind == "python":  # in the root's stand-in, which is then first on sys.path
            file = cwd / _PY_FILE
            file.write_text(script)
            cmd = [sys.executable, str(file)]
        else:
            file = Path(tmp) / _DOCTEST_FILE
            file.write_text(script)
            flags = ["-o", "ELLIPSIS", "-o", "NORMALIZE_WHITESPACE"]
            cmd = [sys.executable, "-m", "doctest", *flags, str(file)]
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                cmd,
                cwd=cwd,
                env=block_env(repo),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            try:
                returncode: int | None = proc.wait(timeout=block.timeout_s)
            except subprocess.TimeoutExpired:
                returncode = None
            finally:
                try:  # the block's own leftovers (a server started with &) and a timeout
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        output = log.read_text(errors="replace")
    failed_line = None
    if kind in ("shell", "console"):
        hits = re.findall(rf"{_ERR_TRAP} (\d+)", output)
        if hits:  # bash gives a continued command's last line: report its first
            n = int(hits[-1]) - 2  # index in the block's lines
            lines = script.splitlines()
            for group in _commands(lines, lambda ln: ln.strip() != ""):
                if n in group:
                    n = group[0]
            failed_line = block.line + 1 + n
        output = re.sub(rf"{_ERR_TRAP} .*\n?", "", output)
    elif kind == "python":  # the innermost frame of the block in the traceback
        hits = re.findall(rf'{re.escape(_PY_FILE)}", line (\d+)', output)
        if hits:
            failed_line = block.line + int(hits[-1])
    else:  # doctest's report names the first failing example
        hits = re.findall(rf'{re.escape(_DOCTEST_FILE)}", line (\d+)', output)
        if hits:
            failed_line = block.line + int(hits[0])
    return Result(returncode, output, failed_line, notes)
