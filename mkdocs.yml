site_name: myometrium
site_description: Lattices of excitable uterine cells under sparse adaptive control
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
nav:
  - Getting started: index.md
  - The model in the code: model.md
  - Tutorials: tutorials.md
  - Movies and the explorer: see.md
  - Gallery: gallery.md
  - Reproduction reports:
      - How to reproduce: reproduction.md
      - Quick profile: reproduction/quick/report.md
  - API reference:
      - Parameters and tissue: api/params.md
      - Simulation: api/engine.md
      - Analysis: api/analysis.md
      - Movies, explorer: api/face.md
exclude_docs: |
  make_movies.sh
  make_gallery.py
  gallery/figures.md
  tutorials/__pycache__/
