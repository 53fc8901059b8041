"""Source rules of the C core that review alone would let slip (issue 18).

Every function in ``firmware/core`` (sources and headers) is at most 100 lines, signature
to closing brace.
The scan relies on clang-format's layout (``make lint`` enforces it): a function's
opening and closing braces sit alone in column 0, which no other brace does.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE_SRC = ROOT / "firmware" / "core" / "src"
CORE_INCLUDE = ROOT / "firmware" / "core" / "include" / "safeyaw"
MAX_FUNCTION_LINES = 100


def function_lengths(text: str) -> list[tuple[str, int]]:
    """(signature's first line, length in lines) of each function defined in ``text``."""
    lines = text.split("\n")
    found = []
    for i, line in enumerate(lines):
        if line != "{":
            continue
        start = i
        while start > 0:
            above = lines[start - 1].rstrip()
            if not above or above.endswith((";", "}", "*/")) or above.startswith("#"):
                break
            start -= 1
        end = lines.index("}", i)
        found.append((lines[start].strip(), end - start + 1))
    return found


def test_scan_measures_a_known_function_and_flags_a_long_one():
    short = "/* doc */\nstatic int f(int a,\n             int b)\n{\n    return a + b;\n}\n"
    assert function_lengths(short) == [("static int f(int a,", 5)]
    body = "".join(f"    x += {k};\n" for k in range(MAX_FUNCTION_LINES))
    long = "int g(void)\n{\n    int x = 0;\n" + body + "    return x;\n}\n"
    [(name, n)] = function_lengths(long)
    assert name == "int g(void)" and n > MAX_FUNCTION_LINES


def test_no_core_function_over_100_lines():
    too_long, total = [], 0
    for path in sorted([*CORE_SRC.glob("*.[ch]"), *CORE_INCLUDE.glob("*.h")]):
        found = function_lengths(path.read_text())
        total += len(found)
        too_long += [(path.name, name, n) for name, n in found if n > MAX_FUNCTION_LINES]
    # 249 functions when this was written (lizard finds the same ones in src): far fewer means
    # the scan no longer matches the layout.
    assert total >= 200, f"only {total} functions found: the scan no longer matches the layout"
    assert not too_long, f"functions over {MAX_FUNCTION_LINES} lines: {too_long}"
