"""Every page of the built book, as a reader's browser shows it, with no internet.

For each page in ``_toc.yml`` (picked up automatically, new chapters included) headless
Chromium loads the page from a local server and the test checks that:

- the page loads (HTTP 200) with no console error, page error or failed request, except the
  known harmless messages of Jupyter Book 1 in ``KNOWN_HARMLESS`` (each with its reason);
- no request goes to a host other than the local server (offline reading: MathJax, the theme,
  fonts and images all come from the book's own files); such requests are blocked and fail;
- every ``<img>`` has loaded (``naturalWidth > 0``) and every stylesheet has loaded;
- every internal link points to a file of the built book, and its ``#anchor``, if any, to an
  ``id`` in that file;
- on pages with math, MathJax has typeset every math element (``mjx-container`` inside each
  ``.math`` element, no ``mjx-merror``), so no raw TeX is left;
- the navigation sidebar lists every page and every part caption of the toc;
- the page has a title heading and does not overflow the window sideways; tables and display
  equations wider than the text column (they scroll sideways) are reported as warnings, and a
  table that ``book/_static/mbrl-book.js`` left wider than the column (it draws such tables as
  cards on a phone and in smaller type elsewhere) fails;
- the rendered text shows no raw markdown table syntax (``| --- |`` rows, lines of ``|`` cells)
  and no ``NBVAL`` marker, outside code;
- every image of a figure or an animation in the text has a visible caption and an alt text
  that is not its file's path (``book/_ext/mbrl_book_theme.py`` takes it from the caption);
- every figure image drawn at less than 80% of its own width can be enlarged
  (``mbrl-book.js`` marks it; ``test_shrunk_figure_enlarges`` opens and closes one);
- the header offers one search entry point, and the visible sidebar button works: on a phone it
  opens the table of contents, on a desktop it folds the sidebar away;
- while ``repository.url`` in ``_config.yml`` is empty, no page links to Binder, Colab or a
  repository (those buttons would lead nowhere).

Each page is checked twice, in a desktop window (1280 px) and a phone's (390 px); a full-page
screenshot of each is saved under ``tests/browser/screenshots/`` (``<page>.png`` and
``<page>@phone.png``).
"""

from __future__ import annotations

import re
import time
import warnings
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
import yaml

from mbrl_lib.experiments.plots import MIN_SCREEN_TEXT_PX, book_style_smallest_font

BOOK_ROOT = Path(__file__).resolve().parents[2]
TOC_FILE = BOOK_ROOT / "_toc.yml"
SOURCE_SUFFIXES = (".md", ".ipynb", ".rst")
LOCAL_HOSTS = {"127.0.0.1", "localhost"}
# URL schemes that never leave the browser.
INTERNAL_SCHEMES = {"data", "blob", "about", "javascript", "mailto"}
PAGE_TIMEOUT_MS = 30_000
# How long the page must go without an open request before the checks read it (Playwright's own
# "networkidle" also uses 500 ms), and how long to wait for that at most.
QUIET_MS = 500
SETTLE_TIMEOUT_MS = 60_000
MAX_SCREENSHOT_HEIGHT = 16_000  # Chromium's largest texture is 16384 px


# ---------------------------------------------------------------------------------------------
# The table of contents
# ---------------------------------------------------------------------------------------------


def _docname(file_entry: str) -> str:
    """``notebooks/00_x.ipynb`` or ``notebooks/00_x`` -> ``notebooks/00_x``."""
    name = file_entry.strip().lstrip("/")
    for suffix in SOURCE_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def _entries(items: list[dict]) -> list[str]:
    """Docnames of a list of toc entries and their nested sections, in reading order."""
    names: list[str] = []
    for item in items or []:
        if "file" in item:
            names.append(_docname(str(item["file"])))
        elif "glob" in item:
            pattern = str(item["glob"])
            found = sorted(
                {
                    _docname(p.relative_to(BOOK_ROOT).as_posix())
                    for suffix in SOURCE_SUFFIXES
                    for p in BOOK_ROOT.glob(pattern + suffix)
                }
            )
            names.extend(found)
        # "url" entries are external links: not pages of the book.
        names.extend(_entries(item.get("sections", [])))
        for sub in item.get("parts", []):
            names.extend(_entries(sub.get("chapters", [])))
    return names


@dataclass(frozen=True)
class Toc:
    """The book's pages (docnames, root first) and its parts (caption -> their pages)."""

    pages: list[str]
    parts: dict[str, list[str]] = field(default_factory=dict)


def read_toc(path: Path = TOC_FILE) -> Toc:
    """Parse a Jupyter Book 1 ``_toc.yml`` (``jb-book`` or ``jb-article`` format)."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or "root" not in data:
        raise ValueError(f"{path}: expected a mapping with a 'root' entry, got {data!r}")
    pages = [_docname(str(data["root"]))]
    parts: dict[str, list[str]] = {}
    for part in data.get("parts", []):
        chapters = _entries(part.get("chapters", []))
        if part.get("caption"):
            parts[str(part["caption"])] = chapters
        pages.extend(chapters)
    pages.extend(_entries(data.get("chapters", [])))
    pages.extend(_entries(data.get("sections", [])))
    # A page listed twice is checked once.
    return Toc(pages=list(dict.fromkeys(pages)), parts=parts)


TOC = read_toc()
CONFIG_FILE = BOOK_ROOT / "_config.yml"


def repository_url(path: Path = CONFIG_FILE) -> str:
    """``repository.url`` of the book's ``_config.yml`` ("" when unset)."""
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    return str((data.get("repository") or {}).get("url") or "").strip()


# ---------------------------------------------------------------------------------------------
# Known harmless browser messages
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Harmless:
    """A console message, page error or failed response that is known and harmless."""

    kind: str  # "console", "pageerror" or "response"
    text: str  # regex searched in the message text ("" matches any)
    url: str  # regex searched in the URL the message is about ("" matches any)
    why: str

    def matches(self, kind: str, text: str, url: str) -> bool:
        return (
            kind == self.kind
            and re.search(self.text, text) is not None
            and re.search(self.url, url) is not None
        )


KNOWN_HARMLESS = (
    Harmless(
        "console",
        r"Got invalid theme mode",
        "",
        "pydata-sphinx-theme logs it on every page before it reads the mode it stored",
    ),
    Harmless(
        "console",
        r"Failed to load resource: .*\b404\b",
        r"/favicon\.ico$",
        "the browser asks for /favicon.ico; the book has no favicon",
    ),
    Harmless("response", r"^404$", r"/favicon\.ico$", "same /favicon.ico request"),
)


def _harmless(kind: str, text: str, url: str = "") -> bool:
    return any(h.matches(kind, text, url) for h in KNOWN_HARMLESS)


def _is_local(url: str) -> bool:
    parts = urlsplit(url)
    return parts.scheme in INTERNAL_SCHEMES or parts.hostname in LOCAL_HOSTS


# ---------------------------------------------------------------------------------------------
# Links and anchors
# ---------------------------------------------------------------------------------------------


@cache
def _ids_in(html_file: Path) -> frozenset[str]:
    """Every ``id``/``name`` attribute in a built HTML file (the targets of ``#anchors``)."""
    text = html_file.read_text(encoding="utf-8", errors="replace")
    return frozenset(re.findall(r"""\s(?:id|name)=["']([^"']+)["']""", text))


def _broken_link(href: str, html_dir: Path) -> str | None:
    """Why a same-site link is broken, or None when it resolves to a file (and anchor)."""
    parts = urlsplit(href)
    rel = unquote(parts.path).lstrip("/")
    target = (html_dir / rel).resolve()
    if not target.is_relative_to(html_dir.resolve()):
        return f"{href}: points outside the built book"
    if target.is_dir():
        target = target / "index.html"
    if not target.is_file():
        return f"{href}: no file {target.relative_to(html_dir.resolve())} in the built book"
    fragment = unquote(parts.fragment)
    if fragment and target.suffix == ".html" and fragment not in _ids_in(target):
        return f"{href}: no element with id '{fragment}' in {target.name}"
    return None


# ---------------------------------------------------------------------------------------------
# Scripts evaluated in the page
# ---------------------------------------------------------------------------------------------

WAIT_FOR_IMAGES_JS = """async () => {
  for (const img of document.images) { img.loading = "eager"; }
  await Promise.all([...document.images].map(img => img.complete ? null :
    new Promise(done => { img.addEventListener("load", done); img.addEventListener("error", done); })));
  return [...document.images]
    .filter(img => !(img.complete && img.naturalWidth > 0))
    .map(img => img.currentSrc || img.src || img.outerHTML.slice(0, 120));
}"""

STYLESHEETS_NOT_LOADED_JS = """() => [...document.querySelectorAll('link[rel="stylesheet"]')]
  .filter(link => !link.sheet).map(link => link.href)"""

MATH_STATE_JS = r"""() => {
  const math = [...document.querySelectorAll(".math")];
  return {
    math: math.length,
    untypeset: math.filter(el => !el.querySelector("mjx-container"))
                   .map(el => el.textContent.trim().slice(0, 80)),
    containers: document.querySelectorAll("mjx-container").length,
    errors: [...document.querySelectorAll("mjx-merror")]
                .map(el => (el.getAttribute("data-mjx-error") || el.textContent).slice(0, 120)),
    // MathJax's noundefined extension shows an unknown macro as red text "\name"
    // instead of an error; its MathML copy says so.
    undefined: [...document.querySelectorAll('mjx-assistive-mml mtext[mathcolor="red"]')]
                .map(el => el.textContent).filter(t => /^\\[A-Za-z]+$/.test(t)),
  };
}"""

MATHJAX_STARTED_JS = """() => Boolean(window.MathJax && window.MathJax.startup)"""

WAIT_FOR_MATHJAX_JS = """() => window.MathJax && window.MathJax.startup
  && window.MathJax.startup.promise && window.MathJax.startup.promise.then(() => true)"""

LINKS_JS = """() => [...document.querySelectorAll("a[href]")].map(a => a.href)"""

SIDEBAR_JS = """() => {
  const nav = document.querySelector("nav.bd-docs-nav");
  if (!nav) { return null; }
  return {
    links: [...nav.querySelectorAll("a[href]")].map(a => a.href),
    captions: [...nav.querySelectorAll(".caption-text")].map(el => el.textContent.trim()),
  };
}"""

# Tables and display equations wider than the text column: they scroll sideways, so a reader
# may miss their right end. Reported as warnings (not failures): the fix is in the page's text.
TOO_WIDE_JS = r"""() => {
const excerpt = (kind, el) => {
  if (kind === "table") { return (el.querySelector("thead") || el).innerText; }
  const items = window.MathJax.startup.document.getMathItemsWithin(el);  // the TeX source
  return items.length ? items[0].math : "";
};
return [
  ...[...document.querySelectorAll(".pst-scrollable-table-container")].map(el => ["table", el]),
  ...[...document.querySelectorAll('mjx-container[display="true"]')].map(el => ["equation", el]),
].filter(([, el]) => el.scrollWidth > el.clientWidth + 4)
 .map(([kind, el]) => {
   const section = el.closest("section[id]");
   return `${kind} ${el.scrollWidth - el.clientWidth} px too wide`
     + (section ? ` in #${section.id}` : "")
     + `: ${excerpt(kind, el).replace(/\s+/g, " ").trim().slice(0, 70)}`;
 });
}"""

# Bold that the source did not ask for: a glued value (myst-nb's span.pasted-text) drawn bold
# outside <strong>/<b>, and paragraphs more than 40% bold (walls of bold tire the reader).
BOLD_JS = r"""() => {
  const article = document.querySelector("article.bd-article") || document.body;
  const bold = el => parseInt(getComputedStyle(el).fontWeight, 10) >= 600;
  const glued = [...article.querySelectorAll("span.pasted-text")]
    .filter(el => bold(el) && !el.closest("strong, b, th, h1, h2, h3, h4, h5, h6, dt, .admonition-title"))
    .map(el => el.textContent.trim().slice(0, 40));
  const heavy = [];
  for (const para of article.querySelectorAll("p, li > p")) {
    if (para.closest(".admonition-title, figcaption, .caption, th, dt, .output")) { continue; }
    const total = para.innerText.replace(/\s+/g, "").length;
    if (total < 80) { continue; }  // a short line may well be all bold (a lead-in, a label)
    let inBold = 0;
    const walker = document.createTreeWalker(para, NodeFilter.SHOW_TEXT);
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      if (node.parentElement && bold(node.parentElement)) { inBold += node.textContent.replace(/\s+/g, "").length; }
    }
    if (inBold > 0.4 * total) { heavy.push(`${Math.round(100 * inBold / total)}% bold: ${para.innerText.trim().slice(0, 60)}`); }
  }
  return {glued, heavy};
}"""

# Math cut off: a formula wider than its box whose overflow does not scroll (the reader cannot
# see its end at all). On a desktop window no formula may be wider than its box even if it
# scrolls; on a phone a long one may scroll.
CLIPPED_MATH_JS = r"""() => {
  // The typeset formula's own width (mjx-math), not the element's scrollWidth: MathJax's hidden
  // MathML copy for screen readers (mjx-assistive-mml) is wider than what is drawn.
  const out = [];
  for (const container of document.querySelectorAll("mjx-container")) {
    const drawn = container.querySelector("mjx-math");
    if (!drawn) { continue; }
    const width = drawn.getBoundingClientRect().width;
    let box = container;  // the first box, from the formula up to its .math element, that clips
    while (box && getComputedStyle(box).overflowX === "visible" && !box.classList.contains("math")) {
      box = box.parentElement;
    }
    if (!box || box.clientWidth === 0 || width <= box.clientWidth + 1) { continue; }
    const ox = getComputedStyle(box).overflowX;
    const items = window.MathJax && window.MathJax.startup ? window.MathJax.startup.document.getMathItemsWithin(container) : [];
    const tex = items.length ? items[0].math : container.textContent;
    const section = container.closest("section[id]");
    out.push({scrolls: ox === "auto" || ox === "scroll",
              text: `${Math.round(width - box.clientWidth)} px wider than its box`
                    + (section ? ` in #${section.id}` : "") + `: ${String(tex).replace(/\s+/g, " ").trim().slice(0, 60)}`});
  }
  return out;
}"""

# Tables that mbrl-book.js should have fitted to the column (cards on a phone, smaller type
# elsewhere) but left as they were: the script did not run, or missed them. A failure, unlike the
# warnings above: it tests the book's own code, not a page's text.
UNFITTED_TABLES_JS = r"""() => [...document.querySelectorAll(".pst-scrollable-table-container")]
  .filter(el => el.clientWidth > 0 && el.scrollWidth > el.clientWidth + 4)
  .filter(el => { const t = el.querySelector(":scope > table");
                  return t && !t.classList.contains("mbrl-cards") && !t.classList.contains("mbrl-dense"); })
  .map(el => (el.querySelector("thead") || el).textContent.replace(/\s+/g, " ").trim().slice(0, 70))"""

# Text a reader sees outside code: raw markdown table rows or nbval markers in it mean that
# something was rendered as plain text that should not be.
READER_TEXT_JS = r"""() => {
  const article = document.querySelector("article.bd-article") || document.body;
  const copy = article.cloneNode(true);
  copy.querySelectorAll("pre, code, .highlight, mjx-container, script, style, .math")
      .forEach(el => el.remove());
  return copy.innerText;
}"""

# Images in the text (cell outputs, figures, animations) without a visible caption.
UNCAPTIONED_IMAGES_JS = r"""() => [...document.querySelectorAll("article.bd-article img")]
  .filter(img => {
    const figure = img.closest("figure");
    const caption = figure && figure.querySelector("figcaption");
    return !(caption && caption.innerText.trim() && caption.getBoundingClientRect().height > 0);
  })
  .map(img => {
    const section = img.closest("section[id]");
    return (img.getAttribute("src") || "").slice(0, 60) + (section ? ` in #${section.id}` : "");
  })"""

# Images whose alt text is a file path (what Sphinx writes when an image has none): a screen
# reader would read the path aloud.
PATH_ALT_JS = r"""() => [...document.querySelectorAll("article.bd-article img")]
  .filter(img => { const alt = (img.getAttribute("alt") || "").trim();
                   return !alt || /\.(png|jpe?g|gif|svg|webp)$/i.test(alt) || alt.includes("_images/"); })
  .map(img => (img.getAttribute("src") || "").slice(0, 60))"""

# Figure images drawn much smaller than their own width (a three-panel plot on a phone) that
# mbrl-book.js did not make enlargeable.
SHRUNK_NOT_ZOOMABLE_JS = r"""() => [...document.querySelectorAll("article.bd-article figure img")]
  .filter(img => !img.closest("a") && img.clientWidth > 0 && img.naturalWidth > 0
                 && img.clientWidth < 0.8 * img.naturalWidth && !img.classList.contains("mbrl-zoomable"))
  .map(img => `${(img.getAttribute("src") || "").slice(0, 60)} (drawn at ${img.clientWidth} of ${img.naturalWidth} px)`)"""

# Search entry points a reader can see (fields and icon buttons).
VISIBLE_SEARCH_JS = r"""() => [...document.querySelectorAll(
    ".search-button-field, .search-button, form.bd-search input")]
  .filter(el => el.getClientRects().length > 0 && getComputedStyle(el).visibility !== "hidden"
                && el.getBoundingClientRect().width > 0).length"""

VISIBLE_PRIMARY_TOGGLE_JS = r"""() => [...document.querySelectorAll(".primary-toggle")]
  .findIndex(el => el.getBoundingClientRect().width > 0 && el.getClientRects().length > 0)"""

# Where the table of contents is after the click: in the opened phone drawer, or on a desktop
# whether the sidebar is folded away.
TOC_STATE_JS = r"""() => {
  const dialog = document.querySelector("#pst-primary-sidebar-modal");
  const nav = document.querySelector("nav.bd-docs-nav");
  const sidebar = document.querySelector("#pst-primary-sidebar");
  const navBox = nav ? nav.getBoundingClientRect() : null;
  return {
    drawerOpen: Boolean(dialog && dialog.open && nav && dialog.contains(nav)),
    navVisible: Boolean(navBox && navBox.width > 0 && navBox.right > 0 && navBox.left < window.innerWidth),
    sidebarFolded: Boolean(sidebar && sidebar.classList.contains("pst-sidebar-hidden")),
  };
}"""

# Buttons of the page header that lead to a repository or an online notebook service (links
# in the text, such as the bibliography's, are not buttons).
LAUNCH_LINKS_JS = r"""() => [
  ...[...document.querySelectorAll(".bd-header-article a[href]")].map(a => a.href)
     .filter(h => /mybinder\.org|colab\.research\.google\.com|github\.com|gitlab\.com/.test(h)),
  ...[...document.querySelectorAll('.bd-header-article [aria-label="Launch interactive content"]')]
     .map(() => "the launch menu"),
]"""

# Words for results still to come. They may appear only while some run of `mbrl reproduce`
# (the assignments' experiments and those past them, 3 seeds each) is unfinished or missing.
PENDING_WORDS = re.compile(r"under way|not committed|so far|not yet", re.IGNORECASE)
RESULTS_DIR = BOOK_ROOT / "results"


@cache
def every_run_finished() -> bool:
    """True when `mbrl report` would list every run as finished (each experiment of
    ``mbrl reproduce --beyond`` at seeds 1 to 3, nothing unfinished under results/)."""
    from mbrl_lib.campaign.reproduce import BEYOND_ASSIGNMENTS, EXPERIMENTS
    from mbrl_lib.campaign.summaries import every_run_finished as finished

    return finished(RESULTS_DIR, [e.label for e in (*EXPERIMENTS, *BEYOND_ASSIGNMENTS)])


RAW_TABLE_ROW = re.compile(r"^\s*\|.*\|.*\|\s*$|\|\s*:?-{3,}:?\s*\|", re.MULTILINE)

LAYOUT_JS = """() => ({
  title: (document.querySelector("article h1, main h1") || {textContent: ""}).textContent.trim(),
  scrollWidth: document.documentElement.scrollWidth,
  innerWidth: window.innerWidth,
  height: document.documentElement.scrollHeight,
})"""


# ---------------------------------------------------------------------------------------------
# The tests
# ---------------------------------------------------------------------------------------------


class TooWideWarning(UserWarning):
    """A table or display equation is wider than the text column (it scrolls sideways)."""


# The matplotlib figures of the chapters' cells, as rendered: file, drawn and shown widths.
FIGURES_JS = r"""() => [...document.querySelectorAll("article.bd-article .cell_output img")]
  .filter(img => img.naturalWidth > 0 && /\.png(\?|$)/.test(img.getAttribute("src") || ""))
  .map(img => ({src: img.getAttribute("src"), natural: img.naturalWidth,
                shown: img.getBoundingClientRect().width}))"""
# The tallest a page may be in a phone's window (390 px wide), before its dropdowns open (the
# book's target, issue 50); the long chapters 1, 3, 5, 7 and 8 have a second page to meet it.
MAX_PHONE_PAGE_HEIGHT = 20_000


def png_dpi(path: Path) -> float | None:
    """The resolution a PNG records (its pHYs chunk, in pixels per metre), in dots per inch."""
    import struct

    data = path.read_bytes()[:4096]
    i = 8
    while i + 8 <= len(data):
        length, kind = struct.unpack(">I", data[i:i + 4])[0], data[i + 4:i + 8]
        if kind == b"pHYs":
            per_metre, _, unit = struct.unpack(">IIB", data[i + 8:i + 17])
            return per_metre * 0.0254 if unit == 1 else None
        if kind == b"IDAT":
            return None
        i += 12 + length
    return None


def small_figure_text(figures: list[dict], page_dir: Path) -> list[str]:
    """Each figure whose smallest text is under 11 px as shown: that text is the style's
    smallest font (pt) at the PNG's dpi, scaled by shown / drawn width."""
    out = []
    for fig in figures:
        path = (page_dir / unquote(fig["src"])).resolve()
        dpi = png_dpi(path) if path.is_file() else None
        if not dpi or not fig["natural"]:
            continue
        px = book_style_smallest_font() / 72 * dpi * fig["shown"] / fig["natural"]
        if px < MIN_SCREEN_TEXT_PX:
            out.append(f"figure {path.name}: smallest text {px:.1f} px on screen "
                       f"(drawn {fig['natural']} px wide, shown {fig['shown']:.0f})")
    return out


def _url_to_page(url: str, base_url: str) -> str | None:
    """``http://127.0.0.1:P/book/setup.html#x`` -> ``book/setup``; None for other sites."""
    if not url.startswith(base_url + "/"):
        return None
    path = unquote(urlsplit(url).path).lstrip("/")
    return path[: -len(".html")] if path.endswith(".html") else path


def _wait_until_quiet(page, in_flight: dict[object, str]) -> list[str]:
    """Wait until no request has been open for ``QUIET_MS``; the URLs still open if that never came.

    Playwright's ``wait_for_load_state("networkidle")`` does the same but, when it times out, says
    only that it timed out (once on CI, for chapter 01 in the phone window, with nothing else
    wrong on the page). Counting the requests ourselves, from the page's request, requestfinished
    and requestfailed events, names what is still open when a page really does hang.
    """
    deadline = time.monotonic() + SETTLE_TIMEOUT_MS / 1000
    quiet_since = None
    while time.monotonic() < deadline:
        if in_flight:
            quiet_since = None
        elif quiet_since is None:
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= QUIET_MS / 1000:
            return []
        page.wait_for_timeout(50)  # lets Playwright deliver the page's events meanwhile
    return sorted(set(in_flight.values()))


def _full_page_screenshot(page, path: Path) -> None:
    """Screenshot the whole page as a window as tall as the page would show it.

    A plain full-page shot keeps the theme's sticky sidebars at one window's height (their
    borders stop, the page's contents list is clipped); a window as tall as the page does not.
    """
    window = page.viewport_size
    height = page.evaluate("() => document.documentElement.scrollHeight")
    if window and window["height"] < height <= MAX_SCREENSHOT_HEIGHT:
        page.set_viewport_size({"width": window["width"], "height": height})
        page.wait_for_timeout(200)  # let the theme re-layout its sidebars
    page.screenshot(path=str(path), full_page=True)


def _click_sidebar_button(page) -> list[str]:
    """Click the visible sidebar button; what went wrong (empty when it did what it should).

    On a phone the table of contents must then be visible in the theme's drawer; on a desktop
    the sidebar must fold away (and the click again brings it back).
    """
    index = page.evaluate(VISIBLE_PRIMARY_TOGGLE_JS)
    if index < 0:
        return ["no visible button to open the table of contents"]
    width = page.viewport_size["width"] if page.viewport_size else 1280
    button = page.locator(".primary-toggle").nth(index)
    button.click()
    page.wait_for_timeout(400)  # the drawer's and the sidebar's transitions
    state = page.evaluate(TOC_STATE_JS)
    problems = []
    if width < 992:
        if not (state["drawerOpen"] and state["navVisible"]):
            problems.append(f"the sidebar button did not show the table of contents ({state})")
        page.keyboard.press("Escape")
    else:
        if not state["sidebarFolded"]:
            problems.append(f"the sidebar button did not fold the sidebar away ({state})")
        button.click()
        page.wait_for_timeout(400)
        if page.evaluate(TOC_STATE_JS)["sidebarFolded"]:
            problems.append("a second click on the sidebar button did not bring the sidebar back")
    return problems


def test_toc_lists_pages() -> None:
    assert TOC.pages, f"{TOC_FILE} lists no pages"
    missing = [
        p for p in TOC.pages if not any((BOOK_ROOT / (p + s)).is_file() for s in SOURCE_SUFFIXES)
    ]
    if missing:
        pytest.fail(f"pages in {TOC_FILE.name} with no source file: {missing}", pytrace=False)


def test_index_redirects_to_root_page(context, base_url: str) -> None:
    page = context.new_page()
    page.goto(base_url + "/index.html", wait_until="load", timeout=PAGE_TIMEOUT_MS)
    page.wait_for_url(f"{base_url}/{TOC.pages[0]}.html*", timeout=PAGE_TIMEOUT_MS)


@pytest.mark.parametrize("docname", TOC.pages)
def test_page(docname: str, context, base_url: str, html_dir: Path, screenshot_dir: Path) -> None:
    html_file = html_dir / f"{docname}.html"
    if not html_file.is_file():
        pytest.fail(f"{docname} is in {TOC_FILE.name} but {html_file} was not built", pytrace=False)

    problems: list[str] = []
    external: list[str] = []
    page = context.new_page()

    # Requests sent and not yet answered (Playwright hands the same Request object to all three
    # events): the checks below wait until none is open.
    in_flight: dict[object, str] = {}

    def on_request(request) -> None:
        in_flight[request] = request.url
        if not _is_local(request.url):
            external.append(f"{request.resource_type} {request.url}")

    def on_request_done(request) -> None:
        in_flight.pop(request, None)

    def block_external(route) -> None:
        # Offline reading: anything the page needs must come from the book's own files.
        if _is_local(route.request.url):
            route.continue_()
        else:
            route.abort("blockedbyclient")

    def on_console(msg) -> None:
        if msg.type != "error":
            return
        url = (msg.location or {}).get("url", "")
        if "ERR_BLOCKED_BY_CLIENT" in msg.text and not _is_local(url):
            return  # an external request we blocked: reported once, below
        if not _harmless("console", msg.text, url):
            problems.append(f"console error: {msg.text} (at {url or 'unknown'})")

    def on_pageerror(err) -> None:
        if not _harmless("pageerror", str(err)):
            problems.append(f"page error: {err}")

    def on_response(response) -> None:
        if response.status >= 400 and not _harmless("response", str(response.status), response.url):
            problems.append(f"HTTP {response.status} for {response.url}")

    def on_requestfailed(request) -> None:
        on_request_done(request)
        if _is_local(request.url):  # external ones are reported below, once
            problems.append(f"request failed: {request.url} ({request.failure})")

    page.on("request", on_request)
    page.on("console", on_console)
    page.on("pageerror", on_pageerror)
    page.on("response", on_response)
    page.on("requestfailed", on_requestfailed)
    page.on("requestfinished", on_request_done)
    context.route("**/*", block_external)

    window = context.window  # "desktop" or "phone" (conftest.py)
    shot_name = docname.replace("/", "__") + ("" if window == "desktop" else f"@{window}") + ".png"
    url = f"{base_url}/{docname}.html"
    start = time.perf_counter()
    try:
        response = page.goto(url, wait_until="load", timeout=PAGE_TIMEOUT_MS)
        assert response is not None and response.status == 200, (
            f"{url}: status {response.status if response else 'none'}"
        )

        broken_images = page.evaluate(WAIT_FOR_IMAGES_JS)
        math = page.evaluate(MATH_STATE_JS)
        if math["math"]:
            # MathJax's script is deferred, so it has run by the load event if it loaded at all.
            if page.evaluate(MATHJAX_STARTED_JS):
                try:
                    page.wait_for_function(WAIT_FOR_MATHJAX_JS, timeout=PAGE_TIMEOUT_MS)
                except Exception as err:  # playwright's TimeoutError
                    problems.append(f"MathJax did not finish typesetting: {err}")
            else:
                problems.append("the page has math but MathJax did not load")
            math = page.evaluate(MATH_STATE_JS)
        still_open = _wait_until_quiet(page, in_flight)
        if still_open:
            problems.append(
                f"requests still open {SETTLE_TIMEOUT_MS / 1000:.0f} s after load and typesetting: "
                f"{still_open[:5]}"
            )
        sheets = page.evaluate(STYLESHEETS_NOT_LOADED_JS)
        links = page.evaluate(LINKS_JS)
        sidebar = page.evaluate(SIDEBAR_JS)
        layout = page.evaluate(LAYOUT_JS)
        too_wide = page.evaluate(TOO_WIDE_JS)
        figures = page.evaluate(FIGURES_JS)
        bold = page.evaluate(BOLD_JS)
        clipped_math = page.evaluate(CLIPPED_MATH_JS)
        unfitted = page.evaluate(UNFITTED_TABLES_JS)
        reader_text = page.evaluate(READER_TEXT_JS)
        uncaptioned = page.evaluate(UNCAPTIONED_IMAGES_JS)
        path_alts = page.evaluate(PATH_ALT_JS)
        not_zoomable = page.evaluate(SHRUNK_NOT_ZOOMABLE_JS)
        searches = page.evaluate(VISIBLE_SEARCH_JS)
        launch_links = page.evaluate(LAUNCH_LINKS_JS)
        toc_state = _click_sidebar_button(page)
    finally:
        # Also when the page failed to load: the shot shows what a reader would have seen.
        try:
            _full_page_screenshot(page, screenshot_dir / shot_name)
        except Exception as err:  # never hide the page's own failure behind this one
            problems.append(f"screenshot failed: {err}")
    elapsed = time.perf_counter() - start

    problems += [f"external request (blocked): {e}" for e in external]
    problems += [f"image not loaded: {src}" for src in broken_images]
    problems += [f"stylesheet not loaded: {href}" for href in sheets]
    if math["math"]:
        if not math["containers"]:
            problems.append(f"{math['math']} math elements but no mjx-container: math not typeset")
        raw = math["untypeset"]
        if raw:
            problems.append(
                f"{len(raw)} of {math['math']} math elements left as raw TeX, e.g. {raw[:3]}"
            )
        problems += [f"MathJax error: {e}" for e in math["errors"]]
        problems += [f"undefined TeX macro: {m}" for m in math["undefined"]]

    same_site = [h for h in links if h.startswith(base_url + "/")]
    broken = {b for h in same_site if (b := _broken_link(h, html_dir)) is not None}
    problems += [f"broken internal link: {b}" for b in sorted(broken)]

    if sidebar is None:
        problems.append("no navigation sidebar (nav.bd-docs-nav)")
    else:
        listed = {_url_to_page(h, base_url) for h in sidebar["links"]}
        listed.add(docname)  # the current page's own entry links to "#"
        # A toc page that was not built fails its own test; here only the built ones count.
        built = [p for p in TOC.pages if (html_dir / f"{p}.html").is_file()]
        missing = [p for p in built if p not in listed]
        if missing:
            problems.append(f"sidebar does not list toc pages {missing}")
        missing_captions = [
            caption
            for caption, part_pages in TOC.parts.items()
            if caption not in sidebar["captions"] and any(p in built for p in part_pages)
        ]
        if missing_captions:
            problems.append(f"sidebar does not show toc parts {missing_captions}")

    if not layout["title"]:
        problems.append("page has no <h1> title")
    if layout["scrollWidth"] > layout["innerWidth"] + 2:
        problems.append(
            f"page is {layout['scrollWidth']} px wide in a {layout['innerWidth']} px window "
            "(something overflows the layout sideways)"
        )

    raw_rows = sorted({m.group(0).strip()[:70] for m in RAW_TABLE_ROW.finditer(reader_text)})
    if raw_rows:
        problems.append(f"raw markdown table syntax in the rendered text: {raw_rows[:3]}")
    if every_run_finished():
        pending = sorted({m.group(0).lower() for m in PENDING_WORDS.finditer(reader_text)})
        if pending:
            problems.append(f"the text speaks of results still to come ({pending}) but every run is finished")
    if "NBVAL" in reader_text:
        problems.append("an NBVAL marker shows in the rendered text (use nbval's cell tags)")
    problems += [f"image without a visible caption: {img}" for img in uncaptioned]
    problems += [f"image whose alt text is its file path: {img}" for img in path_alts]
    problems += [f"figure shrunk with no way to enlarge it: {img}" for img in not_zoomable]
    if searches != 1:
        problems.append(f"{searches} visible search entry points in a {window} window, expected 1")
    if not repository_url() and launch_links:
        problems.append(
            "repository.url is empty but the page links to "
            f"{sorted(set(launch_links))[:3]} (launch/repository buttons should be hidden)"
        )
    problems += toc_state

    problems += [f"table wider than the column, not fitted by mbrl-book.js: {t}" for t in unfitted]
    problems += [f"glued value drawn bold (its source does not mark it): {t!r}" for t in bold["glued"]]
    problems += [f"paragraph mostly bold: {t}" for t in bold["heavy"]]
    problems += [f"math cut off: {m['text']}" for m in clipped_math if not m["scrolls"]]
    if window == "desktop":
        problems += [f"math wider than its box at the desktop width: {m['text']}" for m in clipped_math
                     if m["scrolls"]]

    for item in too_wide:
        warnings.warn(f"{docname}: {item}", TooWideWarning, stacklevel=1)
    # Every figure's text must read at both widths: at the desktop's a wide figure gets the cell
    # tag full-width (it spans the margin); at a phone's mbrl-book.js keeps it at least as wide
    # as its text needs and it scrolls sideways in its own box.
    for item in small_figure_text(figures, html_file.parent):
        fix = ("give its cell the tag full-width, or draw it narrower" if window == "desktop"
               else "mbrl-book.js did not keep it readable (is it in the book's style?)")
        problems.append(f"{item}: {fix}")
    if window == "phone" and layout["height"] > MAX_PHONE_PAGE_HEIGHT:
        problems.append(
            f"{layout['height']} px tall on a phone (at most {MAX_PHONE_PAGE_HEIGHT}): put long "
            "listings in dropdowns, or give the chapter a second page (a section of it in _toc.yml)")

    print(
        f"{docname} ({window}): {elapsed:.2f} s, {layout['height']} px tall, {math['math']} math, "
        f"{len(same_site)} internal links"
    )
    if problems:
        pytest.fail(f"{url}:\n  " + "\n  ".join(problems), pytrace=False)


# A page whose first figure is a three-panel plot, much wider than a phone's column.
WIDE_FIGURE_PAGE = "notebooks/08_beyond"

DIALOG_STATE_JS = r"""() => {
  const dialog = document.querySelector("dialog.mbrl-zoom");
  const img = dialog && dialog.querySelector("img");
  return dialog ? {open: dialog.open, width: img ? img.getBoundingClientRect().width : 0,
                   caption: (dialog.querySelector(".mbrl-zoom-caption") || {innerText: ""}).innerText}
                : {open: false, width: 0, caption: ""};
}"""


def test_shrunk_figure_enlarges(phone_context, base_url: str, html_dir: Path) -> None:
    """On a phone, a wide figure opens at its own size, with its caption, and closes again."""
    if not (html_dir / f"{WIDE_FIGURE_PAGE}.html").is_file():
        pytest.fail(f"{WIDE_FIGURE_PAGE} was not built", pytrace=False)
    page = phone_context.new_page()
    page.goto(f"{base_url}/{WIDE_FIGURE_PAGE}.html", wait_until="load", timeout=PAGE_TIMEOUT_MS)
    page.evaluate(WAIT_FOR_IMAGES_JS)
    img = page.locator("article.bd-article figure img.mbrl-zoomable").first
    img.wait_for(state="attached", timeout=PAGE_TIMEOUT_MS)
    natural = img.evaluate("el => el.naturalWidth")
    drawn = img.evaluate("el => el.clientWidth")
    assert drawn < 0.8 * natural, f"the first figure is drawn at {drawn} of {natural} px"

    button = page.locator("figcaption .mbrl-zoom-open").first
    assert button.is_visible(), "no visible 'Enlarge figure' button under the caption"
    button.click()
    state = page.evaluate(DIALOG_STATE_JS)
    assert state["open"], "the button did not open the dialog"
    assert abs(state["width"] - natural) <= 1, (
        f"the enlarged image is {state['width']} px wide, not its own {natural} px"
    )
    assert state["caption"].strip(), "the dialog does not show the figure's caption"
    page.keyboard.press("Escape")
    assert not page.evaluate(DIALOG_STATE_JS)["open"], "Escape did not close the dialog"

    img.click()
    assert page.evaluate(DIALOG_STATE_JS)["open"], "a click on the image did not open the dialog"
    page.locator("dialog.mbrl-zoom .mbrl-zoom-close").click()
    assert not page.evaluate(DIALOG_STATE_JS)["open"], "the close button did not close the dialog"
    width = page.evaluate("document.documentElement.scrollWidth")
    window = page.evaluate("window.innerWidth")
    assert width <= window + 2, (
        f"the page is {width} px wide in a {window} px window after the dialog"
    )
