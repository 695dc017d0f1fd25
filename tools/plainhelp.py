"""Plain-text ``--help``: the tools' docstrings are reST (for the docs), a terminal is not.

:func:`plain_text` turns the reST a module docstring or a help string uses into what an
operator reads in a terminal (````hil sim-amp```` -> ``hil sim-amp``, ``Examples::`` ->
``Examples:``, ``:class:`X``` -> ``X``); :class:`PlainHelpFormatter` applies it to the
description, the epilog and every option's help, keeping line breaks as written (the
examples are laid out by hand). ``tools.main`` sets it on every parser and subparser, so
no tool's ``add_argument`` lines need to change.
"""

from __future__ import annotations

import argparse
import re

# :role:`text` or :role:`title <target>` (Sphinx roles): keep the text / title
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`(~?)([^`<]*?)(?:\s*<[^>]*>)?`")
_LITERAL = re.compile(r"``(.+?)``")
_EMPHASIS = re.compile(r"(?<![\w*])\*\*?([^*\s][^*]*?)\*\*?(?![\w*])")
_LINK = re.compile(r"`([^`<]+?)\s*<[^>]+>`_+")
_INTERPRETED = re.compile(r"(?<!`)`([^`]+)`(?!`)_*")


def plain_text(text: str) -> str:
    """The reST markup of ``text`` removed, its layout (line breaks, indents) kept."""
    if not text:
        return text
    # "~a.b.C" shows as "C" (Sphinx's rule), "a.b.C" as written
    out = _ROLE.sub(lambda m: m[2].rsplit(".", 1)[-1] if m[1] else m[2], text)
    out = _LITERAL.sub(r"\1", out)
    out = _LINK.sub(r"\1", out)
    out = _INTERPRETED.sub(r"\1", out)
    out = _EMPHASIS.sub(r"\1", out)
    # "Examples::" introduces a literal block; a lone "::" line just ends the paragraph
    out = re.sub(r"(?m)^[ \t]*::[ \t]*\n", "", out)
    out = re.sub(r"(?m)(\S)::[ \t]*$", r"\1:", out)
    out = re.sub(r"(?m)[ \t]+::[ \t]*$", "", out)
    return out


class PlainHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Description and epilog as written (line breaks kept) but without reST markup; option
    help strings are wrapped as usual, also without markup."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain_text(text))

    def _expand_help(self, action: argparse.Action) -> str:
        return plain_text(super()._expand_help(action))


def apply(parser: argparse.ArgumentParser) -> None:
    """Set :class:`PlainHelpFormatter` on ``parser`` and every subparser below it."""
    parser.formatter_class = PlainHelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                apply(sub)
