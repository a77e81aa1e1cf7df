r"""Text helpers the chapters share: glue a sentence's words without quotes, print a wrapped line,
fold a long listing into a dropdown.

>>> Text("three seeds")
three seeds
>>> say("a message", "of several parts,", "wrapped at the book's width")
a message of several parts, wrapped at the book's width
>>> print(dropdown_markdown("Checks", "line 1\nline 2"))
````{admonition} Checks
:class: dropdown
```text
line 1
line 2
```
````
<BLANKLINE>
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


def wrapped(*parts: object, width: int = PAGE_COLUMNS) -> str:
    """One message from ``parts``, wrapped at the page's width (continuation lines indented)."""
    return textwrap.fill(" ".join(map(str, parts)), width, subsequent_indent="    ")


def say(*parts: object, width: int = PAGE_COLUMNS) -> None:
    """Print one message from ``parts``, wrapped at the page's width (continuation lines indented)."""
    print(wrapped(*parts, width=width))


def dropdown_markdown(title: str, text: str) -> str:
    """Markdown for a chapter: ``text`` in a collapsed dropdown titled ``title``, in a code block
    (long lines scroll inside it instead of widening the page)."""
    return f"````{{admonition}} {title}\n:class: dropdown\n```text\n{text}\n```\n````\n"


class Listing:
    """Lines a cell collects as it checks or reports (:meth:`say`), shown at the end as one
    collapsed dropdown (:meth:`show`): a long log, in the book, is folded away."""

    def __init__(self, title: str) -> None:
        self.title, self.lines = title, []

    def say(self, *parts: object) -> None:
        self.lines.append(wrapped(*parts))

    def show(self) -> None:
        if self.lines:
            from IPython.display import Markdown, display

            display(Markdown(dropdown_markdown(self.title, "\n".join(self.lines))))
