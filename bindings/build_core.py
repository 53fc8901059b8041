"""cffi (API mode) build of the safeyaw C core as ``safeyaw._core``.

The cdef is the part of each public header between ``SY_CDEF_BEGIN`` and
``SY_CDEF_END``; array sizes named by integer macros of ``config.h``, or of the header
itself, are replaced by their values (cffi's API mode then checks every struct layout
against the compiler's). Every ``firmware/core/src/*.c`` is compiled in, and so are the
simulator's compiled plant and closed loop (``python/safeyaw/sim/_plant.c``, float64
simulation code that is never flown; its cdef block is in ``_plant.h`` beside it), which
call the core's tracks and controller, and the app's firmware-independent adapter
(``firmware/app/src/sy_adapter.c``) with its host shim (``firmware/app/host``), which the
udp fake runs.
"""

from __future__ import annotations

import re
from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parent.parent
CORE = ROOT / "firmware" / "core"
INCLUDE = CORE / "include"
# Headers whose cdef blocks use another header's types come after it; the rest follow
# alphabetically.
_ORDER = [
    "status.h",
    "perception.h",
    "qp.h",
    "safety.h",
    "control.h",
    "tracks.h",
    "controller.h",
    "protocol.h",
]
HEADERS = sorted(
    (INCLUDE / "safeyaw").glob("*.h"),
    key=lambda h: (_ORDER.index(h.name) if h.name in _ORDER else len(_ORDER), h.name),
)
SOURCES = sorted((CORE / "src").glob("*.c"))
SIM = ROOT / "python" / "safeyaw" / "sim"
SIM_HEADER = SIM / "_plant.h"
SIM_SOURCES = [SIM / "_plant.c"]
# The app's firmware-independent adapter (the udp fake runs it) and its host shim.
APP = ROOT / "firmware" / "app"
APP_HEADERS = [APP / "src" / "sy_adapter.h", APP / "host" / "sy_shim_host.h"]
APP_SOURCES = [APP / "src" / "sy_adapter.c", APP / "host" / "sy_shim_host.c"]

_CDEF_BLOCK = re.compile(r"/\* SY_CDEF_BEGIN \*/(.*?)/\* SY_CDEF_END \*/", re.S)
_MACRO_SIZE = re.compile(r"\[([^\]]*[A-Za-z_][^\]]*)\]")
_INT_DEFINE = re.compile(r"^#define\s+(SY_\w+)\s+(\d+)\b", re.M)
_COMMENT = re.compile(r"/\*.*?\*/", re.S)
# A private header included inside a cdef block: its struct is declared to cffi
# without the fields from the SY_CDEF_OPAQUE marker on (a partial struct: cffi takes
# the size and the layout from the compiler).
_PRIVATE_INCLUDE = re.compile(r'^#include "(safeyaw/internal/\w+\.h)"$', re.M)
_PRIVATE_STRUCT = re.compile(
    r"typedef struct \{([^{}]*?)/\* SY_CDEF_OPAQUE\b[^{}]*?\}\s*(\w+);", re.S
)


def _private_cdef(match: re.Match[str]) -> str:
    text = (INCLUDE / match.group(1)).read_text()
    structs = [
        f"typedef struct {{{m.group(1)}...; }} {m.group(2)};"
        for m in _PRIVATE_STRUCT.finditer(text)
    ]
    if not structs:
        raise ValueError(f"{match.group(1)}: no struct with an SY_CDEF_OPAQUE marker")
    return "\n".join(structs)


def _array_size(match: re.Match[str], macros: dict[str, int]) -> str:
    expr = re.sub(r"\b(SY_\w+)\b", lambda m: str(macros[m.group(1)]), match.group(1))
    if not re.fullmatch(r"[\d\s+*()-]+", expr):
        raise ValueError(f"array size {match.group(1)!r} is not an integer macro expression")
    return f"[{eval(expr)}]"  # digits and + - * ( ) only


def cdef_source() -> str:
    """Concatenate the cdef blocks of all public headers, in include order."""
    macros = {k: int(v) for k, v in _INT_DEFINE.findall((INCLUDE / "safeyaw/config.h").read_text())}
    blocks = []
    for header in [*HEADERS, SIM_HEADER, *APP_HEADERS]:
        text = header.read_text()
        macros.update((k, int(v)) for k, v in _INT_DEFINE.findall(text))  # its own sizes
        for block in _CDEF_BLOCK.findall(text):
            code = _COMMENT.sub("", _PRIVATE_INCLUDE.sub(_private_cdef, block))
            blocks.append(_MACRO_SIZE.sub(lambda m: _array_size(m, macros), code))
    return "\n".join(blocks)


def make_builder(absolute_paths: bool = False) -> FFI:
    """The FFI builder; paths are relative for setuptools, absolute for ``--inplace``."""

    def path(p: Path) -> str:
        return str(p if absolute_paths else p.relative_to(ROOT))

    builder = FFI()
    builder.cdef(cdef_source())
    builder.set_source(
        "safeyaw._core",
        "\n".join(
            [
                *(f'#include "safeyaw/{h.name}"' for h in HEADERS),
                '#include "_plant.h"',
                *(f'#include "{h.name}"' for h in APP_HEADERS),
            ]
        ),
        sources=[path(s) for s in [*SOURCES, *SIM_SOURCES, *APP_SOURCES]],
        include_dirs=[
            path(INCLUDE),
            path(CORE / "src"),
            path(SIM),
            path(APP / "src"),
            path(APP / "host"),
        ],
        extra_compile_args=["-std=c99", "-O2", "-fno-fast-math", "-ffp-contract=off"],
        libraries=["m"],
    )
    return builder


ffibuilder = make_builder()

if __name__ == "__main__":
    import sys

    # --inplace: build python/safeyaw/_core*.so for development (PYTHONPATH=python).
    tmpdir = ROOT / ("python" if "--inplace" in sys.argv else "build/cffi")
    make_builder(absolute_paths=True).compile(tmpdir=str(tmpdir), verbose=False)
