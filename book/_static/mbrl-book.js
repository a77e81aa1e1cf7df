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

// Tables wider than the text column. On a phone (below the stylesheet's 576 px breakpoint) such
// a table reads as cards: one card per row, each cell under its column's name (class
// "mbrl-cards" and a data-label per cell; mbrl-book.css draws them), if it has a single header
// row and no merged cells, so that every cell has one column name. Wider windows, and tables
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

  function update() {
    for (const box of document.querySelectorAll("article .pst-scrollable-table-container")) {
      const table = box.querySelector(":scope > table");
      if (!table) continue;
      table.classList.remove("mbrl-cards", "mbrl-dense");
      if (!overflows(box)) continue;
      const names = narrow.matches ? columnNames(table) : null;
      if (names) {
        label(table, names);
        table.classList.add("mbrl-cards");
      } else {
        table.classList.add("mbrl-dense");
      }
    }
  }

  let pending = 0;
  const later = () => { cancelAnimationFrame(pending); pending = requestAnimationFrame(update); };
  document.addEventListener("DOMContentLoaded", update);
  window.addEventListener("load", update);  // after fonts and MathJax have set the widths
  // Only a change of width can change what fits; a phone's address bar showing or hiding as
  // the reader scrolls resizes the window's height alone, many times.
  let width = window.innerWidth;
  window.addEventListener("resize", () => {
    if (window.innerWidth === width) return;
    width = window.innerWidth;
    later();
  });
  document.addEventListener("toggle", later, true);  // <details> dropdowns; toggle does not bubble
})();
