"""Text helpers the chapters share: glue a sentence's words without quotes, print a wrapped line.

>>> Text("three seeds")
three seeds
>>> say("a message", "of several parts,", "wrapped at the book's width")
a message of several parts, wrapped at the book's width
"""

from __future__ import annotations

import textwrap

PAGE_COLUMNS = 88
"""Characters of a printed output line that fit the book's text column at its desktop width."""


class Text(str):
    """A string whose repr is itself, so that ``{glue:text}`` shows it without quotes."""

    def __repr__(self) -> str:
        return str(self)


def glue_text(key: str, text: str) -> None:
    """Glue ``text`` under ``key`` for the chapter's prose (``{glue:text}`key```), showing nothing."""
    from myst_nb import glue

    glue(key, Text(text), display=False)


def say(*parts: object, width: int = PAGE_COLUMNS) -> None:
    """Print one message from ``parts``, wrapped at the page's width (continuation lines indented)."""
    print(textwrap.fill(" ".join(map(str, parts)), width, subsequent_indent="    "))
