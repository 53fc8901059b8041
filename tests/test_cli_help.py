"""Every ``safeyaw`` help text speaks to users: no reStructuredText markup, and no words
about the code's modules or functions."""

from __future__ import annotations

import re

import pytest

from safeyaw.cli import build_parser

FORBIDDEN = re.compile(r"``|:func:|:mod:|:class:|:meth:|\bmodules?\b|\bfunctions?\b|safeyaw\.\w+\.")


def _helps() -> dict[str, str]:
    parser = build_parser()
    out = {"safeyaw": parser.format_help()}
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        out[name] = p.format_help()
        for a in p._actions:  # nested subcommands (bench m4 / host)
            if a.__class__.__name__ == "_SubParsersAction":
                out.update({f"{name} {n}": q.format_help() for n, q in a.choices.items()})
    return out


@pytest.mark.parametrize("command", sorted(_helps()))
def test_help_speaks_to_users(command):
    text = _helps()[command]
    assert text.strip()
    bad = FORBIDDEN.findall(text)
    assert not bad, f"safeyaw {command} --help: {bad}"
