"""The PDF of the book (``make pdf``, book/_ext/book_pdf.py), checked against the built HTML.

``make test-browser`` prints the PDF before it runs these tests. The checks: one outline entry per
page of ``_toc.yml``, in order, titled like the page; every page printed onto at least one sheet;
at least as many images in the PDF as the pages show; and math typeset, not left as TeX.
"""

from __future__ import annotations

import re
from html import unescape
from pathlib import Path

import pytest
from book_pdf import PDF_NAME, toc_pages  # book/_ext, on the path through conftest.py

RAW_TEX = re.compile(r"\\(?:begin|end)\{|\\frac|\\mathbb|\\hat\b|\\sum_|\$\$")


ARTICLE = re.compile(r'<article class="bd-article"[^>]*>(.*?)</article>', re.DOTALL)
IMG = re.compile(r"<img\b")
H1 = re.compile(r"<h1[^>]*>(.*?)</h1>", re.DOTALL)


def _article(html_dir: Path, docname: str) -> tuple[str, int]:
    """The page's title (its first h1, as text) and the number of images in its article."""
    html = (html_dir / f"{docname}.html").read_text(encoding="utf-8")
    article = ARTICLE.search(html)
    assert article, f"{docname}.html has no <article class=\"bd-article\">"
    h1 = H1.search(article.group(1))
    title = unescape(re.sub(r"<[^>]+>", "", h1.group(1))).replace("#", "").strip() if h1 else ""
    return title, len(IMG.findall(article.group(1)))


@pytest.fixture(scope="module")
def pdf(html_dir: Path):
    from pypdf import PdfReader

    path = html_dir / PDF_NAME
    if not path.is_file():
        pytest.fail(f"{path} is missing: run `make pdf` (make test-browser prints it first)", pytrace=False)
    return PdfReader(path)


def test_outline_lists_every_page_in_order(pdf, html_dir: Path) -> None:
    pages = toc_pages()
    outline = [item for item in pdf.outline if not isinstance(item, list)]
    titles = [item.title for item in outline]
    expected = [_article(html_dir, p)[0] for p in pages]
    assert titles == expected, f"outline {titles} != the pages' titles {expected}"
    starts = [pdf.get_destination_page_number(item) for item in outline] + [len(pdf.pages)]
    empty = [pages[i] for i in range(len(pages)) if starts[i + 1] <= starts[i]]
    assert not empty, f"pages printed onto no sheet of the PDF: {empty}"
    assert len(pdf.pages) >= len(pages)


def test_figures_and_math_are_intact(pdf, html_dir: Path) -> None:
    shown = sum(_article(html_dir, p)[1] for p in toc_pages())
    printed = sum(len(page.images) for page in pdf.pages)
    assert shown > 0
    assert printed >= shown, f"the PDF holds {printed} images, the pages show {shown}"
    raw = []
    for number, page in enumerate(pdf.pages, start=1):
        for match in RAW_TEX.finditer(page.extract_text() or ""):
            raw.append(f"sheet {number}: {match.group(0)!r}")
    assert not raw, f"TeX left untypeset in the PDF: {raw[:5]}"
