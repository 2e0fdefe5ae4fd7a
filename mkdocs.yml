site_name: tralign
site_description: Image alignment for visual teach-and-repeat navigation, and its honest evaluation
docs_dir: docs
strict: true
exclude_docs: |
  *.py
  results/*.json
theme:
  name: material
  font: false          # no Google Fonts: the build and the site work offline
  features:
    - navigation.sections
    - content.code.copy
extra_css:
  - stylesheets/extra.css   # method names in tables never wrap mid-name
hooks:
  - docs/hooks.py      # result tables from docs/results/*.json; dead links in the built site fail --strict
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            docstring_style: sphinx
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started:
      - The first hour: first-hour.md
      - Experiments and run folders: experiments.md
      - Data sets and formats: datasets.md
  - Methods:
      - Methods: methods.md
      - GRIEF: grief.md
      - Learned features: learned-features.md
      - Heat maps: heatmaps.md
      - Siamese networks: snn.md
      - Fusion and confidence: fusion-confidence.md
      - Experiences and neighbours: experiences.md
      - Night and bad light: night.md
      - Glare: glare.md
      - Motion blur: reblur.md
  - Evaluation:
      - Results: results.md
      - Robustness: robustness.md
      - Statistics: statistics.md
      - Reports: reports.md
      - Speed: speed.md
  - Robots:
      - In a robot loop: robot.md
      - Navigation model: navigation.md
      - Reliability: reliability.md
  - Reference:
      - Python API: api.md
      - Development: development.md
