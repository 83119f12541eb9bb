# The documentation site: `make docs` (or `.venv/bin/mkdocs build --strict`) builds it into site/;
# `.venv/bin/mkdocs serve` previews it at http://127.0.0.1:8000/ while editing docs/.
site_name: torchrl-sketch
site_description: >-
  Deep Robot Sketching on TorchRL: a Double-DQN agent redraws Quick, Draw! sketches on an 84 x 84
  canvas and the humanoid robot TEO executes its strokes in SAPIEN.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/sphinx_roles.py

theme:
  name: material
  font: false        # the system fonts: the site needs nothing from the network
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

extra_css:
  - stylesheets/extra.css

# Every link inside docs/ must resolve (--strict turns these warnings into errors); a file of the
# repository outside docs/ is named as code, not linked. A page missing from the nav is still built.
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            heading_level: 2

nav:
  - Overview: index.md
  - Getting started: getting-started.md
  - The paper and its open decisions: paper.md
  - Training: training.md
  - Results:
      - The shipped agent, ablations, Table 3: results.md
      - Double-DQN from the DAgger network: double-dqn.md
      - Planning at decision time: planning.md
      - Paper-literal Table 3: table3_paper_literal.md
      - Table 3 over all 345 categories: table3_all_categories.md
  - Evaluation: evaluation.md
  - Robot execution: robot.md
  - Other arms: arms.md
  - Pen plotters: plotter.md
  - The 345-category classifier: classifier.md
  - Data: data.md
  - Gymnasium: gymnasium.md
  - Browser app and JSON API: serve.md
  - Benchmarks: benchmarks.md
  - Code layout: layout.md
  - API reference:
      - Packages: api/index.md
      - Canvas geometry: api/canvas.md
      - Configs and precision: api/config.md
      - Data: api/data.md
      - Environments: api/envs.md
      - Models: api/models.md
      - Training: api/training.md
      - Evaluation: api/evaluation.md
      - Robot: api/robot.md
