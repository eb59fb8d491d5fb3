site_name: arma
site_description: Autoregressive meta-actions for unified controllable trajectory generation (Hydra + Lightning)
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Data: data.md
  - Tokens and labels: tokens-and-labels.md
  - Training: training.md
  - Controllable generation: generation.md
  - Evaluation: evaluation.md
  - Released models: release.md
  - Model cards: models.md
  - Reproducing the paper: reproducing.md
  - Benchmarks: benchmarks.md
  - Results: results.md
  - Architecture: architecture.md
  - Contributing: contributing.md
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
