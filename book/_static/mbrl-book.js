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
