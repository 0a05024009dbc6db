site_name: vompc-edu
site_description: Velocity obstacles inside distributed MPC for formation control
repo_name: vompc-edu
docs_dir: docs
strict: true

# Figures and executed notebooks are generated from the library, never committed:
# scripts/docs_hooks.py draws stale figures, executes stale notebooks and serves both
# from build/docs-generated/ as images/ and notebooks/ (see docs/notebooks/index.md).
hooks:
  - scripts/docs_hooks.py
  # MathJax is served from the site itself (from a PyPI package), never from a CDN.
  - scripts/mathjax_hook.py

theme:
  name: material
  # no web fonts: the site reads the same in a lecture hall with no network
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      allow_errors: false
      include_source: true
      cache: false
      # MathJax 3 is loaded for every page below; this keeps nbconvert from also loading
      # MathJax 2 on notebook pages.
      custom_mathjax_url: "data:text/javascript,"
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - attr_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.snippets
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

extra_javascript:
  - javascripts/mathjax.js
  - javascripts/mathjax/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The viewer: viewer.md
  - 'Viewer lab: predict, then run': viewer-lab.md
  - Theory:
      - theory/index.md
      - Notation: theory/notation.md
      - Robot model: theory/model.md
      - Velocity obstacles and OCA: theory/velocity-obstacles.md
      - MPC as a QP: theory/mpc-qp.md
      - Successive linearisation: theory/successive-linearisation.md
      - Distributed formation control: theory/formation.md
  - Paper to code: paper-to-code.md
  - Scenario file format: scenario-format.md
  - Solvers and backends: solvers.md
  - Robustness: robustness.md
  - Benchmarks: benchmarks.md
  - Sweeps and Monte Carlo studies: sweeps.md
  - When does VO-MPC beat VO?: vo-vs-mpc.md
  - Reproducing the paper: reproducing.md
  - Notebooks:
      - notebooks/index.md
      - 1 Velocity obstacles: notebooks/01_velocity_obstacles.ipynb
      - 2 MPC as a QP: notebooks/02_mpc_as_qp.ipynb
      - 3 Successive linearisation: notebooks/03_successive_linearisation.ipynb
      - 4 Formation tracking: notebooks/04_formation_tracking.ipynb
      - 5 VO-MPC with moving obstacles: notebooks/05_vompc_moving_obstacles.ipynb
      - 6 Solvers compared: notebooks/06_solvers_compared.ipynb
      - 7 Capstone, a study of your own: notebooks/07_capstone_study.ipynb
  - API reference:
      - api/index.md
      - vompc_edu.checks: api/checks.md
      - vompc_edu.halfplane: api/halfplane.md
      - vompc_edu.geometry: api/geometry.md
      - vompc_edu.rows: api/rows.md
      - vompc_edu.models: api/models.md
      - vompc_edu.formation: api/formation.md
      - vompc_edu.settings: api/settings.md
      - vompc_edu.qp: api/qp.md
      - vompc_edu.backends: api/backends.md
      - vompc_edu.plans: api/plans.md
      - vompc_edu.mpc: api/mpc.md
      - vompc_edu.step_kernels: api/step_kernels.md
      - vompc_edu.baselines: api/baselines.md
      - vompc_edu.controllers: api/controllers.md
      - vompc_edu.scenario: api/scenario.md
      - vompc_edu.sim: api/sim.md
      - vompc_edu.metrics: api/metrics.md
      - vompc_edu.plots: api/plots.md
      - vompc_edu.palette: api/palette.md
      - vompc_edu.sweep: api/sweep.md
      - vompc_edu.report: api/report.md
      - vompc_edu.cli: api/cli.md
      - vompc_edu.exercises: api/exercises.md
