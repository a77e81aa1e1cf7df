"""The book as one PDF, printed from its built HTML by headless Chromium (``make pdf``).

Each page of ``_toc.yml``, in its order, is opened from a local web server, printed once its
images have loaded and MathJax has typeset its math, and the printed pages are joined into one
file with an outline entry per page (:mod:`pypdf`). Dropdowns of prose, tables and solutions are
opened before printing (paper cannot open them); hidden code stays hidden, as it is on screen.
Writes ``_build/html/mbrl-book.pdf`` by default, beside the HTML, where the intro links to it.

Run from the repository root, after the book is built::

    python book/_ext/book_pdf.py            # _build/html -> _build/html/mbrl-book.pdf

It prints, per page, the PDF pages and figures it wrote; the browser test checks the file
(page and figure counts against the HTML, no raw TeX in its text).
"""

from __future__ import annotations

import argparse
import functools
import io
import os
import sys
import threading
import time
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
PDF_NAME = "mbrl-book.pdf"
# Debian's real binary first: the /usr/bin/chromium wrapper script works too but prints a
# shell warning on every start. CHROMIUM_PATH overrides both. (The browser test uses these too.)
CHROMIUM_CANDIDATES = ("/usr/lib/chromium/chromium", "/usr/bin/chromium")
# Flags measured to work headless on this kind of machine (no GPU, root, no network); the
# last three keep Chromium from calling home, which the browser test's offline check would flag.
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
PAGE_TIMEOUT_MS = 120_000

# What a printed page waits for: every image loaded (lazy ones too) and MathJax's typesetting.
SETTLE_JS = """async () => {
  for (const img of document.images) { img.loading = "eager"; }
  await Promise.all([...document.images].map(img => img.complete ? null :
    new Promise(done => { img.addEventListener("load", done); img.addEventListener("error", done); })));
  if (window.MathJax && window.MathJax.startup && window.MathJax.startup.promise) {
    await window.MathJax.startup.promise;
  }
}"""

# Open the dropdowns that hold reading matter; not those that hide a cell's code (myst-nb's
# hide-input toggles sit above the input) -- on screen a reader opens those on purpose.
OPEN_DROPDOWNS_JS = """() => {
  let opened = 0;
  for (const d of document.querySelectorAll("article.bd-article details")) {
    if (d.classList.contains("above-input") || d.querySelector(":scope > .cell_input")) continue;
    if (!d.open) { d.open = true; opened += 1; }
  }
  return opened;
}"""

# The images a reader sees in the article: what the PDF must carry.
ARTICLE_IMAGES_JS = """() => [...document.querySelectorAll("article.bd-article img")]
  .filter(img => img.naturalWidth > 0 && !img.closest("details:not([open])")).length"""

TITLE_JS = """() => (document.querySelector("article h1") || {textContent: document.title})
  .textContent.replace(/#$/, "").trim()"""


def toc_pages(toc_file: Path = ROOT / "_toc.yml") -> list[str]:
    """Docnames of ``_toc.yml`` in reading order, root first (a jb-book table of contents)."""
    data = yaml.safe_load(toc_file.read_text(encoding="utf-8"))
    pages = [str(data["root"])]

    def walk(entries: list[dict]) -> None:
        for entry in entries or []:
            if "file" in entry:
                pages.append(str(entry["file"]))
            walk(entry.get("sections", []))

    for part in data.get("parts", []):
        walk(part.get("chapters", []))
    walk(data.get("chapters", []))
    return [str(Path(p).with_suffix("")) for p in dict.fromkeys(pages)]


def find_chromium() -> str:
    """The Chromium binary (``CHROMIUM_PATH`` first); an error that says how to get one."""
    candidates = [os.environ["CHROMIUM_PATH"]] if os.environ.get("CHROMIUM_PATH") else list(CHROMIUM_CANDIDATES)
    for candidate in candidates:
        if Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise SystemExit(f"error: no Chromium at {', '.join(candidates)}. Install Debian's package "
                     "(`apt-get install -y chromium`, as root; `make install-chromium` does it) "
                     "or set CHROMIUM_PATH.")


class QuietHandler(SimpleHTTPRequestHandler):
    """Static file handler that does not print a log line per request."""

    def log_message(self, format: str, *args: object) -> None:
        pass


def print_book(html_dir: Path, out: Path, pages: list[str]) -> list[dict]:
    """Print ``pages`` of the built book in ``html_dir`` into one PDF at ``out``.

    Returns one record per page: docname, title, first PDF page (0-based), PDF pages, images.
    """
    from playwright.sync_api import sync_playwright
    from pypdf import PdfReader, PdfWriter

    missing = [p for p in pages if not (html_dir / f"{p}.html").is_file()]
    if missing:
        raise SystemExit(f"error: {html_dir} lacks {missing}: build the book first (`make book`)")
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(QuietHandler, directory=str(html_dir)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    writer = PdfWriter()
    records: list[dict] = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=find_chromium(), args=CHROMIUM_ARGS)
            # A window as wide as an A4 page's text (the print layout lays out to the paper).
            context = browser.new_context(viewport={"width": 1000, "height": 1400})
            for docname in pages:
                start = time.perf_counter()
                page = context.new_page()
                page.goto(f"{base}/{docname}.html", wait_until="load", timeout=PAGE_TIMEOUT_MS)
                page.evaluate(OPEN_DROPDOWNS_JS)
                page.evaluate(SETTLE_JS)
                page.emulate_media(media="print")
                title = page.evaluate(TITLE_JS)
                images = page.evaluate(ARTICLE_IMAGES_JS)
                data = page.pdf(format="A4", print_background=True, outline=False,
                                margin={"top": "16mm", "bottom": "16mm", "left": "14mm", "right": "14mm"})
                page.close()
                reader = PdfReader(io.BytesIO(data))
                first = len(writer.pages)
                writer.append(reader)
                writer.add_outline_item(title=title, page_number=first)
                records.append({"docname": docname, "title": title, "first_page": first,
                                "pages": len(reader.pages), "images": images})
                print(f"{docname}: {len(reader.pages)} PDF pages, {images} images "
                      f"({time.perf_counter() - start:.1f} s)", flush=True)
            browser.close()
    finally:
        server.shutdown()
        server.server_close()
    writer.add_metadata({"/Title": "Model-based reinforcement learning, an interactive book"})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".pdf.tmp")
    with tmp.open("wb") as f:
        writer.write(f)
    tmp.replace(out)  # a reader never meets half a file
    return records


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--html", type=Path, default=ROOT / "_build" / "html", help="the built book")
    parser.add_argument("--out", type=Path, default=None, help=f"the PDF (default: HTML/{PDF_NAME})")
    args = parser.parse_args(argv)
    out = args.out or args.html / PDF_NAME
    start = time.perf_counter()
    records = print_book(args.html, out, toc_pages())
    total = sum(r["pages"] for r in records)
    print(f"{out}: {total} pages, {sum(r['images'] for r in records)} images, "
          f"{out.stat().st_size / 1e6:.1f} MB ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
