"""The book's own small Sphinx extension: five fixes to the Jupyter Book 1 theme stack.

Loaded from ``_config.yml`` (``sphinx.local_extensions``). Each fix is checked in a real
browser by ``tests/browser/test_book_pages.py``.

1. **Scripts written twice.** Jupyter Book 1 (with sphinx-thebe 0.3.1 and sphinx-togglebutton
   0.4.5) puts their inline set-up scripts into every page twice; the second
   ``const THEBE_JS_URL`` is a JavaScript error on every page. Sphinx misses the duplicates
   because one copy is registered with file name ``None`` and the other with ``""``. Identical
   scripts are kept once.
2. **Sidebar buttons and header** (``book/_static/mbrl-book.js`` and ``mbrl-book.css``).
   pydata-sphinx-theme 0.17 binds its sidebar drawers to the *first* ``.primary-toggle`` and
   ``.secondary-toggle`` of the page, which are in its own header; sphinx-book-theme 1.3 hides
   that header's buttons and shows its own, which nothing binds, so on a phone the table of
   contents could not be opened. The script forwards clicks of the visible buttons to the bound
   ones; the stylesheet hides the theme header, whose second search field duplicated the
   sidebar's.
3. **Repository and launch buttons only for a real repository.** ``repository.url`` in
   ``_config.yml`` is the one setting: while it is empty, the book shows no repository, issue,
   Binder or Colab buttons (they would lead to a repository that does not exist); once it is
   set, all of them appear.
4. **One citation style.** The text cites author-year ("Nagabandi et al., 2018",
   ``bibtex_reference_style: author_year``); pybtex's default labels in the bibliography were
   initials ("NKFL18"). The style ``authoryear`` registered here labels the list the same way
   and sorts it by author, year and title; every entry's URL or DOI is printed as a link.
5. **Alt text for plots.** A notebook's plot becomes a figure with a caption (the cell's
   ``mystnb.figure`` metadata) but its image has no alt text, so Sphinx writes the file's path
   (``../_images/ac85....png``) into ``alt``, which is what a screen reader reads aloud and what
   shows when the image fails to load. Such images get the first sentence of their caption
   (math as its TeX source without backslashes), and the figure's caption is read after it.
   Images that were given an alt text (``{figure}`` with ``:alt:``) keep theirs.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from docutils import nodes
from pybtex.plugin import register_plugin
from pybtex.style.formatting.unsrt import Style as UnsrtStyle
from pybtex.style.labels import BaseLabelStyle
from sphinx.application import Sphinx

STATIC_DIR = Path(__file__).resolve().parents[1] / "_static"


def _last_names(person: Any) -> str:
    return " ".join(str(part) for part in person.rich_last_names).replace("{", "").replace("}", "")


class AuthorYearLabels(BaseLabelStyle):
    """Labels "Sutton, 1991", "Hafner and Ha, 2019", "Nagabandi et al., 2018" (fix 4)."""

    def format_labels(self, sorted_entries: Any) -> Any:
        for entry in sorted_entries:
            people = entry.persons.get("author") or entry.persons.get("editor") or []
            names = [_last_names(p) for p in people]
            if not names:
                who = entry.fields.get("title", entry.key)
            elif len(names) == 1:
                who = names[0]
            elif len(names) == 2:
                who = f"{names[0]} and {names[1]}"
            else:
                who = f"{names[0]} et al."
            yield f"{who}, {entry.fields.get('year', 'n.d.')}"


class AuthorYearStyle(UnsrtStyle):
    """pybtex's ``unsrt`` entries, sorted by author, year and title, with author-year labels."""

    default_label_style = AuthorYearLabels
    default_sorting_style = "author_year_title"


register_plugin("pybtex.style.formatting", "authoryear", AuthorYearStyle)


def _configure_repository_buttons(app: Sphinx, config: Any) -> None:
    """Repository, issue and launch buttons iff ``repository.url`` is set (fix 3)."""
    options = config.html_theme_options
    has_repository = bool(str(options.get("repository_url", "")).strip())
    options["use_repository_button"] = has_repository
    options["use_issues_button"] = has_repository
    if not has_repository:
        # sphinx-book-theme builds Binder/Colab links from the repository URL; without one
        # there is nothing to launch.
        options["launch_buttons"] = {}


def _drop_duplicate_scripts(
    app: Sphinx, pagename: str, templatename: str, context: dict, doctree: Any
) -> None:
    """Keep each script of a page once: same file, or same inline body (fix 1)."""
    scripts = context.get("script_files")
    if not scripts:
        return
    seen: set[tuple[str, str]] = set()
    kept = []
    for script in scripts:
        attributes = getattr(script, "attributes", {})
        # An inline script is registered once with filename None and once with "" (which
        # is why Sphinx's own check for duplicates misses it).
        key = (str(getattr(script, "filename", script) or ""), str(attributes.get("body", "")))
        if key in seen:
            continue
        seen.add(key)
        kept.append(script)
    context["script_files"] = kept


def _plain_text(node: nodes.Node) -> str:
    """A caption's words as plain text; math as its TeX source without the backslashes."""
    if isinstance(node, nodes.math):
        return node.astext().replace("\\", "")
    if isinstance(node, nodes.Text):
        return str(node)
    return "".join(_plain_text(child) for child in node.children)


def first_sentence(text: str, limit: int = 200) -> str:
    """The first sentence of ``text`` (up to its full stop), at most ``limit`` characters.

    >>> first_sentence("Three noise sequences. Every step has variance 1.")
    'Three noise sequences.'
    >>> first_sentence("Returns of seeds 1-3 (mean 396.9 ± 22.9) against the band")
    'Returns of seeds 1-3 (mean 396.9 ± 22.9) against the band'
    """
    text = " ".join(text.split())
    match = re.search(r"[.!?](\s|$)", text)
    sentence = text[: match.end()].strip() if match else text
    if len(sentence) > limit:
        sentence = sentence[: limit - 1].rsplit(" ", 1)[0] + "…"
    return sentence


def _alt_text_from_captions(app: Sphinx, doctree: nodes.document, docname: str) -> None:
    """Give a captioned image without alt text its caption's first sentence (fix 5)."""
    for figure in doctree.findall(nodes.figure):
        captions = [child for child in figure.children if isinstance(child, nodes.caption)]
        if not captions:
            continue
        text = first_sentence(_plain_text(captions[0]))
        if not text:
            continue
        for image in figure.findall(nodes.image):
            alt = image.get("alt", "")
            uri = str(image.get("uri", ""))
            if not alt or alt == uri or alt.endswith(Path(uri).name):
                image["alt"] = text


def _refresh_static_files(app: Sphinx, exception: Exception | None) -> None:
    """Copy the book's own stylesheet and script into the output again after every build.

    Sphinx copies static files only when it writes pages, so an incremental build after an edit
    of ``book/_static/`` alone (no page outdated) kept serving the old ``mbrl-book.css``."""
    if exception is not None or app.builder.format != "html":
        return
    out = Path(app.outdir) / "_static"
    if not out.is_dir():
        return
    for source in STATIC_DIR.iterdir():
        target = out / source.name
        if source.is_file() and (not target.exists() or target.read_bytes() != source.read_bytes()):
            target.write_bytes(source.read_bytes())


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("config-inited", _configure_repository_buttons)
    app.config.html_static_path.append(str(STATIC_DIR))
    # The least scale at which a figure's smallest text still reads (mbrl-book.js keeps phone
    # figures at least this wide); computed from the book's figure style, in one place.
    from mbrl_lib.experiments.plots import book_figure_least_scale

    app.add_js_file(None, body=f"window.MBRL_FIGURE_LEAST_SCALE = {book_figure_least_scale():.4f};")
    app.add_js_file("mbrl-book.js", loading_method="defer")
    app.add_css_file("mbrl-book.css")
    # After the themes' own handlers, so that the final list of scripts is the one cleaned.
    app.connect("html-page-context", _drop_duplicate_scripts, priority=900)
    app.connect("doctree-resolved", _alt_text_from_captions)
    app.connect("build-finished", _refresh_static_files)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
