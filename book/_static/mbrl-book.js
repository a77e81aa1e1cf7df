// Sidebar buttons that work (see book/_ext/mbrl_book_theme.py, fix 2).
// pydata-sphinx-theme binds its drawers to the first .primary-toggle / .secondary-toggle of the
// page (in its hidden header); sphinx-book-theme shows other buttons with the same classes.
// A click on any other one is passed to the bound one, which opens the drawer on a phone and
// folds the sidebar away on a wide screen.
document.addEventListener("DOMContentLoaded", () => {
  for (const kind of ["primary-toggle", "secondary-toggle"]) {
    const buttons = [...document.querySelectorAll("." + kind)];
    const bound = buttons[0];
    for (const button of buttons.slice(1)) {
      button.addEventListener("click", (event) => {
        event.preventDefault();
        event.stopPropagation();
        bound.click();
      });
    }
  }
});

// Config names in table cells (num_agent_train_steps_per_iter) may break after an underscore,
// the way a reader would split them, instead of widening their column off a phone's screen
// (the stylesheet keeps them from breaking anywhere else). <wbr> adds no character to a copy.
document.addEventListener("DOMContentLoaded", () => {
  for (const span of document.querySelectorAll("article td code.literal span.pre, article th code.literal span.pre")) {
    const parts = span.textContent.split("_");
    if (parts.length < 2) continue;
    span.textContent = parts[0];
    for (const part of parts.slice(1)) {
      span.append("_", document.createElement("wbr"), part);
    }
  }
});

// Runs update() once the page has loaded (fonts, MathJax and images have their sizes by then)
// and again, at most once per frame, whenever what fits the column can change: the window's
// width (a phone turned sideways; a phone's address bar showing or hiding as the reader scrolls
// resizes the height alone, many times) or a dropdown opening (what is inside a closed one has
// no size yet). Returns the scheduling function, for other triggers.
function refitOnLayoutChange(update) {
  let pending = 0;
  const later = () => { cancelAnimationFrame(pending); pending = requestAnimationFrame(update); };
  window.addEventListener("load", update);
  let width = window.innerWidth;
  window.addEventListener("resize", () => {
    if (window.innerWidth === width) return;
    width = window.innerWidth;
    later();
  });
  document.addEventListener("toggle", later, true);  // <details> dropdowns; toggle does not bubble
  return later;
}

// Tables wider than the text column. On a phone (below the stylesheet's 576 px breakpoint) such
// a table reads as cards: one card per row, each cell under its column's name (class
// "mbrl-cards" and a data-label per cell; mbrl-book.css draws them), if it has a single header
// row and no merged cells, so that every cell has one column name, and if it is mostly words
// (a table of numbers stays a table, see mostlyNumbers). Wider windows, and tables
// that cannot be cards, get a smaller, tighter type (class "mbrl-dense"); one that still does not
// fit scrolls sideways inside its own box. Checked again when the window is resized (a phone
// turned sideways) and when a dropdown opens (a table in a closed one has no width yet).
(() => {
  const narrow = window.matchMedia("(max-width: 575.98px)");

  function columnNames(table) {
    const head = table.tHead;
    if (!head || head.rows.length !== 1) return null;
    if (table.querySelector("[colspan]:not([colspan='1']), [rowspan]:not([rowspan='1'])")) return null;
    return [...head.rows[0].cells].map((cell) => cell.textContent.trim());
  }

  function label(table, names) {
    for (const body of table.tBodies) {
      for (const row of body.rows) {
        [...row.cells].forEach((cell, i) => {
          if (names[i]) cell.dataset.label = names[i];
        });
      }
    }
  }

  const overflows = (box) => box.clientWidth > 0 && box.scrollWidth > box.clientWidth + 2;

  // A table of numbers reads across its rows (a seed's values side by side, one column against
  // the next), which cards would pull apart into a tall stack: on a phone it stays a table, in
  // the tighter type, and scrolls sideways. Numbers: cells such as "-289.7 ± 10.9", "1,000",
  // "12%", "0.98x" or "-"; a table is numeric when at least 60% of its body cells are.
  const NUMBER = /^[-+−–]?[\d.,]+\s*(%|x|×|s|ms|min|h)?(\s*(±|\+-)\s*[\d.,]+)?(\s*\([^)]*\))?$|^[-–—]$/;
  function mostlyNumbers(table) {
    const cells = [...table.tBodies].flatMap((body) => [...body.rows].flatMap((row) => [...row.cells]));
    if (!cells.length) return false;
    const numeric = cells.filter((cell) => NUMBER.test(cell.textContent.trim())).length;
    return numeric >= 0.6 * cells.length;
  }

  function update() {
    for (const box of document.querySelectorAll("article .pst-scrollable-table-container")) {
      const table = box.querySelector(":scope > table");
      if (!table) continue;
      table.classList.remove("mbrl-cards", "mbrl-dense");
      if (!overflows(box)) continue;
      const names = narrow.matches && !mostlyNumbers(table) ? columnNames(table) : null;
      if (names) {
        label(table, names);
        table.classList.add("mbrl-cards");
      } else {
        table.classList.add("mbrl-dense");
      }
    }
  }

  document.addEventListener("DOMContentLoaded", update);
  refitOnLayoutChange(update);
})();

// Figures shrunk to fit the column (a three-panel plot on a phone is a third of its width) can
// be enlarged: a click on the image, or on the "Enlarge figure" button added under its caption,
// opens it at its own pixel size in a full-window dialog that scrolls both ways, with the
// caption under it. Escape, the close button or a click beside the image closes it. Only
// images drawn at less than 80% of their own width get this; checked again when the width of
// the window changes, like the tables above. Images that a widget draws after the page has
// loaded (chapter 1's interactive plot) are checked when they appear; having no alt text (the
// book's own images get theirs from book/_ext/mbrl_book_theme.py), they get the first sentence
// of their figure's caption.
(() => {
  const SHRUNK = 0.8;
  let dialog = null;

  function openDialog(img) {
    if (!dialog) {
      dialog = document.createElement("dialog");
      dialog.className = "mbrl-zoom";
      dialog.setAttribute("aria-label", "Enlarged figure");
      const close = document.createElement("button");
      close.type = "button";
      close.className = "mbrl-zoom-close";
      close.setAttribute("aria-label", "Close the enlarged figure");
      close.textContent = "×";
      close.addEventListener("click", () => dialog.close());
      const box = document.createElement("div");
      box.className = "mbrl-zoom-box";
      // A click beside the image (on the box, not on what it holds) closes the dialog.
      box.addEventListener("click", (event) => { if (event.target === box) dialog.close(); });
      dialog.append(close, box);
      dialog.addEventListener("close", () => { box.replaceChildren(); });
      document.body.append(dialog);
    }
    const box = dialog.querySelector(".mbrl-zoom-box");
    const copy = document.createElement("img");
    copy.src = img.currentSrc || img.src;
    copy.alt = img.alt;
    copy.style.width = img.naturalWidth + "px";
    const items = [copy];
    const caption = img.closest("figure")?.querySelector("figcaption");
    if (caption) {
      const text = caption.cloneNode(true);
      text.querySelectorAll(".mbrl-zoom-open, a.headerlink").forEach((el) => el.remove());
      const p = document.createElement("div");
      p.className = "mbrl-zoom-caption";
      p.style.maxWidth = img.naturalWidth + "px";
      p.append(...text.childNodes);
      // A link in the caption (an equation, a section) leads into the page: close to show it.
      p.querySelectorAll("a").forEach((a) => a.addEventListener("click", () => dialog.close()));
      items.push(p);
    }
    box.replaceChildren(...items);
    dialog.showModal();
    box.scrollTo(0, 0);
  }

  // The rule of first_sentence() in book/_ext/mbrl_book_theme.py, for images drawn in the browser.
  function captionSentence(caption) {
    const text = (caption.querySelector(".caption-text") || caption).textContent;
    const words = text.replace(/\s+/g, " ").trim();
    const end = words.search(/[.!?](\s|$)/);
    return end < 0 ? words : words.slice(0, end + 1);
  }

  // On a phone, a chapter's figure (a matplotlib PNG in the book's style) is not shrunk below
  // the scale at which its smallest text is 11 px on screen (MBRL_FIGURE_LEAST_SCALE, set by
  // book/_ext/mbrl_book_theme.py from the style): a wider one keeps that width and scrolls
  // sideways inside its own box, under a caption that stays in the column. Wider windows show
  // every figure whole (a wide one spans the margin: the cell tag full-width).
  const narrow = window.matchMedia("(max-width: 575.98px)");
  const leastScale = window.MBRL_FIGURE_LEAST_SCALE || 0;

  function keepReadable() {
    for (const img of document.querySelectorAll("article.bd-article .cell_output img")) {
      if (!/\.png(\?|$)/.test(img.getAttribute("src") || "") || !img.naturalWidth) continue;
      let box = img.parentElement.classList.contains("mbrl-figure-scroll") ? img.parentElement : null;
      if (narrow.matches && leastScale) {
        if (!box) {
          box = document.createElement("div");
          box.className = "mbrl-figure-scroll";
          img.before(box);
          box.append(img);
        }
        img.style.minWidth = Math.ceil(leastScale * img.naturalWidth) + "px";
      } else {
        img.style.minWidth = "";
      }
    }
  }

  function update() {
    keepReadable();
    for (const img of document.querySelectorAll("article.bd-article figure img")) {
      const figure = img.closest("figure");
      const caption = figure.querySelector("figcaption");
      if (!img.getAttribute("alt") && caption) img.alt = captionSentence(caption);
      if (img.closest("a") || !img.naturalWidth) continue;
      const shrunk = img.clientWidth > 0 && img.clientWidth < SHRUNK * img.naturalWidth;
      img.classList.toggle("mbrl-zoomable", shrunk);
      let button = caption?.querySelector(".mbrl-zoom-open");
      if (shrunk && caption && !button) {
        button = document.createElement("button");
        button.type = "button";
        button.className = "mbrl-zoom-open";
        button.textContent = "Enlarge figure";
        // The figure's image at the time of the click: a widget may have drawn a new one.
        button.addEventListener("click", () => openDialog(figure.querySelector("img.mbrl-zoomable") || img));
        caption.append(button);
      }
      if (button) button.hidden = !shrunk;
      if (!img.dataset.mbrlZoom) {
        img.dataset.mbrlZoom = "1";
        img.addEventListener("click", () => { if (img.classList.contains("mbrl-zoomable")) openDialog(img); });
      }
    }
  }

  const later = refitOnLayoutChange(update);
  // Images added later (widgets render after the load event) are checked once they have loaded.
  const watch = new MutationObserver((records) => {
    for (const record of records) {
      for (const node of record.addedNodes) {
        if (node.nodeType !== Node.ELEMENT_NODE) continue;
        const images = node.tagName === "IMG" ? [node] : node.querySelectorAll("img");
        for (const img of images) {
          if (img.complete) later();
          else img.addEventListener("load", later, { once: true });
        }
      }
    }
  });
  document.addEventListener("DOMContentLoaded", () => {
    const article = document.querySelector("article.bd-article");
    if (article) watch.observe(article, { childList: true, subtree: true });
  });
})();
