# Table of contents. A chapter is listed once its notebook exists.
format: jb-book
root: book/intro
parts:
  - caption: Getting started
    chapters:
      - file: book/setup
      - file: notebooks/00_getting_started
  - caption: Theory
    numbered: true
    chapters:
      - file: notebooks/01_simulation_lemma
        sections:
          - file: notebooks/01_dependence_at_work
  - caption: Learning and using models
    numbered: true
    chapters:
      - file: notebooks/02_dynamics_models
      - file: notebooks/03_mpc
        sections:
          - file: notebooks/03_mpc_full_scale
      - file: notebooks/04_ablations
      - file: notebooks/05_cem
        sections:
          - file: notebooks/05_cem_in_the_loop
      - file: notebooks/06_mbpo
  - caption: Results
    numbered: true
    chapters:
      - file: notebooks/07_results
        sections:
          - file: notebooks/07_precision_and_curves
  - caption: Beyond the assignments
    numbered: true
    chapters:
      - file: notebooks/08_beyond
        sections:
          - file: notebooks/08_beyond_full_scale
  - caption: Where next
    chapters:
      - file: book/field_map
  - caption: Reference
    chapters:
      - file: book/sweeps
      - file: book/glossary
      - file: book/bibliography
