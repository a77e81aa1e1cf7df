# One entry point for readers, instructors and CI. `make help` lists the targets.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# 2 cores: one torch thread per process keeps parallel jobs from thrashing.
export OMP_NUM_THREADS ?= 2
export MKL_NUM_THREADS ?= 2
export MUJOCO_GL ?= egl
export PYDEVD_DISABLE_FILE_VALIDATION := 1
# idle OpenMP threads sleep instead of spinning: spinning threads slow everything else on 2 cores
export OMP_WAIT_POLICY ?= PASSIVE

.PHONY: help venv book pdf test test-fast test-checks test-unit test-notebooks test-book test-browser install-chromium vendor-js lab notebooks bench media report clean

help:
	@echo "make book       build the HTML book into _build/html (creates .venv first if needed)"
	@echo "make test       everything CI checks: ruff, unit tests and doctests, every notebook under nbval, book build with warnings as errors, browser test"
	@echo "make test-fast  the inner loop (under 90 s on 2 cores): ruff and the unit tests not marked slow"
	@echo "make test-browser  every page of the built book in headless Chromium, offline (screenshots in tests/browser/screenshots/)"
	@echo "make lab        open the notebooks in JupyterLab"
	@echo "make notebooks  re-execute every notebook in place (commits their outputs)"
	@echo "make bench      speed benchmarks (not part of make test)"
	@echo "make pdf        the book as one PDF, _build/html/mbrl-book.pdf, printed by Chromium from the built HTML (about 2 minutes)"
	@echo "make media      re-make the book's animations in book/media/ (a few minutes)"
	@echo "make clean      remove build outputs (keeps .venv; 'make distclean' removes it too)"

$(STAMP): requirements.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (mbrl)" >/dev/null
	@touch $(STAMP)

venv: $(STAMP)

book: $(STAMP)
	$(VENV)/bin/jupyter-book build . --path-output . -q
	@echo "Book built: $(CURDIR)/_build/html/index.html"

# Two pytest workers, one per core (pytest-xdist). --dist loadfile keeps each test file, and each
# notebook with its kernel, on one worker; the files are handed out in the order given, longest
# first, so that the two workers finish together. Every process runs one torch thread
# (MBRL_NUM_THREADS for the notebooks' kernels).
XDIST := -n 2 --dist loadfile --no-loadscope-reorder
PYTEST := MBRL_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(VENV)/bin/pytest -q -p no:cacheprovider
# Every notebook runs under --nbval-lax, in one session with the unit tests and the docstrings'
# examples. Chapter 01 (both its pages) is checked strictly all the same: every code cell of it carries the tag
# nbval-check-output (or nbval-ignore-output, as --nbval would honour), which --nbval-lax compares
# exactly as --nbval does (tests/test_notebooks_meta.py holds every cell to one of the two).
# The notebooks are listed longest first; a notebook not named here still runs (appended at the end).
LONGEST_FIRST := $(patsubst %,notebooks/%.ipynb,06_mbpo 04_ablations 05_cem_in_the_loop 08_beyond 03_mpc 05_cem 02_dynamics_models 08_beyond_full_scale 01_dependence_at_work 07_precision_and_curves 01_simulation_lemma 07_results 03_mpc_full_scale 00_getting_started)
LAX_NOTEBOOKS := $(LONGEST_FIRST) $(filter-out $(LONGEST_FIRST),$(sort $(wildcard notebooks/*.ipynb)))
RUFF := $(VENV)/bin/ruff check mbrl_lib tests benchmarks book/media book/_ext notebooks
SLOW_TESTS := tests/test_packaging.py tests/test_one_writer.py tests/test_robustness.py tests/test_sweep.py

# The book build (-W) needs no notebook to run, so it is made beside the checks (each side's
# output is printed when that side is done: --output-sync). The browser test comes after them:
# it times a few interactions (the sidebar folds within 400 ms, say), which a machine busy with
# the checks would make flaky.
test: $(STAMP)
	@echo "make test: the checks (ruff, unit tests, notebooks, doctests) beside the book build with -W, each printed when done; then the browser test"
	$(MAKE) --no-print-directory -j2 --output-sync=target test-checks test-book
	$(MAKE) --no-print-directory test-browser

# The unit tests, the notebooks and the docstrings' examples in one two-worker session, so that
# neither core waits for the other stage.
test-checks: $(STAMP)
	$(RUFF)
	$(PYTEST) $(XDIST) --nbval-lax --nbval-cell-timeout=600 --doctest-modules \
	  $(firstword $(LAX_NOTEBOOKS)) $(SLOW_TESTS) $(wordlist 2,99,$(LAX_NOTEBOOKS)) tests mbrl_lib

# The inner loop: ruff and the unit tests that are not marked slow (no notebooks, no book).
test-fast: $(STAMP)
	$(RUFF)
	$(PYTEST) $(XDIST) -m "not slow" tests

test-unit: $(STAMP)
	$(RUFF)
	$(PYTEST) $(XDIST) tests
	@# the docstrings' examples run as written
	$(PYTEST) --doctest-modules mbrl_lib

test-notebooks: $(STAMP)
	@# chapter 01's cells all carry nbval-check-output: compared as strictly as --nbval would
	$(PYTEST) $(XDIST) --nbval-lax --nbval-cell-timeout=600 $(LAX_NOTEBOOKS)

test-book: $(STAMP)
	rm -rf _build/html _build/.doctrees
	$(VENV)/bin/jupyter-book build . --path-output . -W -n --keep-going -q
	@echo "Book built with warnings as errors: $(CURDIR)/_build/html/index.html"

# The browser test drives Debian's chromium (Playwright's own browser download cannot work
# here). Installed with apt-get when missing and running as root (CI runs as root on a fresh
# machine); otherwise a clear error. Quiet and instant when it is already there.
CHROMIUM_BIN ?= /usr/lib/chromium/chromium
install-chromium:
	@if [ ! -x "$(CHROMIUM_BIN)" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "Installing Debian's chromium for the browser test (apt-get, about a minute)"; \
	    log=$$(mktemp); \
	    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } >$$log 2>&1; then \
	      cat $$log >&2; rm -f $$log; \
	      echo "error: 'apt-get install chromium' failed (output above); the browser test needs it" >&2; exit 1; \
	    fi; rm -f $$log; \
	  else \
	    echo "error: the browser test needs Debian's chromium ($(CHROMIUM_BIN) is missing)." \
	      "Install it as root: apt-get update && apt-get install -y chromium" >&2; exit 1; \
	  fi; \
	fi

# Builds the book (incremental, seconds) and checks every page of the toc in a real browser, two
# pages at a time (two pytest-xdist workers, each with its own Chromium).
# No pytest cache: a .pytest_cache/README.md in the book root breaks the -W build of test-book.
# The PDF is printed first: the intro links to it, and tests/browser/test_book_pdf.py checks it.
test-browser: $(STAMP) install-chromium
	$(VENV)/bin/jupyter-book build . --path-output . -q
	CHROMIUM_PATH=$(CHROMIUM_BIN) $(VENV)/bin/python book/_ext/book_pdf.py
	MBRL_BROWSER_TESTS=1 CHROMIUM_PATH=$(CHROMIUM_BIN) $(VENV)/bin/pytest -q -p no:cacheprovider -n 2 tests/browser

# The book as one PDF (book/_ext/book_pdf.py): every page of _toc.yml printed by Chromium, in
# order, with an outline entry per page, into _build/html/mbrl-book.pdf (the intro links to it).
pdf: $(STAMP) install-chromium
	$(VENV)/bin/jupyter-book build . --path-output . -q
	CHROMIUM_PATH=$(CHROMIUM_BIN) $(VENV)/bin/python book/_ext/book_pdf.py

# Refresh the vendored JavaScript for offline reading (book/_vendor/, see the README.md files
# there) from npm: MathJax, and the Jupyter widget manager with RequireJS.
MATHJAX_VERSION := 3.2.2
HTML_MANAGER_VERSION := 1.0.6
REQUIREJS_VERSION := 2.3.4
vendor-js:
	rm -rf _build/npm && mkdir -p _build/npm/mathjax _build/npm/hm _build/npm/rq
	cd _build/npm && npm pack --silent mathjax@$(MATHJAX_VERSION) \
	  @jupyter-widgets/html-manager@$(HTML_MANAGER_VERSION) requirejs@$(REQUIREJS_VERSION) >/dev/null
	tar xzf _build/npm/mathjax-$(MATHJAX_VERSION).tgz -C _build/npm/mathjax
	tar xzf _build/npm/jupyter-widgets-html-manager-$(HTML_MANAGER_VERSION).tgz -C _build/npm/hm
	tar xzf _build/npm/requirejs-$(REQUIREJS_VERSION).tgz -C _build/npm/rq
	src=_build/npm/mathjax/package; dst=book/_vendor/mathjax; \
	rm -rf $$dst/tex-mml-chtml.js $$dst/input $$dst/output $$dst/LICENSE && \
	mkdir -p $$dst/input/tex $$dst/output/chtml/fonts && \
	cp $$src/es5/tex-mml-chtml.js $$src/LICENSE $$dst/ && \
	cp -r $$src/es5/input/tex/extensions $$dst/input/tex/ && \
	cp -r $$src/es5/output/chtml/fonts/woff-v2 $$dst/output/chtml/fonts/
	src=_build/npm/hm/package; dst=book/_vendor/jupyter-widgets; \
	rm -f $$dst/*.js.LICENSE.txt $$dst/*.embed.js $$dst/embed-amd.js $$dst/*.woff2 $$dst/LICENSE $$dst/require.js && \
	cp $$src/dist/embed-amd.js $$src/dist/*.embed.js $$src/dist/*.woff2 $$src/dist/embed.js.LICENSE.txt $$src/LICENSE $$dst/ && \
	cp _build/npm/rq/package/require.js $$dst/
	rm -rf _build/npm
	@du -sh book/_vendor/*

lab: $(STAMP)
	$(VENV)/bin/jupyter lab notebooks/

notebooks: $(STAMP)
	cd notebooks && for nb in *.ipynb; do \
	  echo "executing $$nb"; \
	  ../$(VENV)/bin/jupyter nbconvert --to notebook --execute --inplace --ExecutePreprocessor.timeout=900 "$$nb" || exit 1; \
	done

# Benchmarks run with OpenMP's spinning wait policy (the libgomp default, and what `mbrl run`
# gets outside make): PASSIVE, right for make test on a shared machine, wakes sleeping worker
# threads at every parallel region and measured up to 2x slower on these small matmuls.
bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; OMP_WAIT_POLICY=ACTIVE $(PY) $$b || exit 1; done

# The book's animations (book/media/*.gif) from the library's own code: trains small models,
# runs MPC and films it; MuJoCo renders headless. A few minutes on 2 cores.
media: $(STAMP)
	MUJOCO_GL=egl $(PY) book/media/make_media.py

clean:
	rm -rf _build .pytest_cache .ruff_cache MUJOCO_LOG.TXT notebooks/MUJOCO_LOG.TXT
	find . -name __pycache__ -not -path "./$(VENV)/*" -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
