site_name: vompc-edu
site_description: Velocity obstacles inside distributed MPC for formation control
repo_name: vompc-edu
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
nav:
  - Home: index.md
  - Scenario file format: scenario-format.md
  - Sweeps and Monte Carlo studies: sweeps.md
