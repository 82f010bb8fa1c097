site_name: jaxsens
site_description: Sensitivity-aware trajectory optimization (PRONTO) in JAX
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Using jaxsens: guide.md
  - The method: method.md
  - The paper's vehicle: vehicle.md
  - Benchmarks: benchmarks.md
  - Tests and limitations: testing.md
  - Notebooks:
      - Quick start: notebooks/quickstart.ipynb
      - The vehicle step by step: notebooks/vehicle_sensitivity.ipynb
      - Tuning the sensitivity weight: notebooks/tuning.ipynb
  - API reference: api.md
markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      ignore_h1_titles: true
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            docstring_style: google
            merge_init_into_class: true
