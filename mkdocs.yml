# The documentation site: `make docs` (mkdocs build --strict into site/). Builds offline: no web
# fonts (theme.font: false), no plugin that downloads anything.
site_name: hopper_rl
site_description: Deep-RL path planning for asteroid hopping rovers (Jiang et al., Acta Astronautica 2020), reproducible.
docs_dir: docs
site_dir: site
use_directory_urls: false   # pages as page.html: site/index.html opens from disk, no server needed
strict: true
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py   # config.md from conf/; the repository's experiment and benchmark pages

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: info
    not_found: warn

theme:
  name: material
  font: false       # no Google Fonts: the build and the site work offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

nav:
  - Home: index.md
  - The model: model.md
  - Agents and training: agents.md
  - The training engine: engine.md
  - Configuration: config.md
  - Experiments and the verdict:
      - Overview: experiments.md
      - Results by experiment: experiments/README.md
      - The verdict: experiments/VERDICT.md
  - Pre-trained planner: planner.md
  - Real small bodies: bodies.md
  - Sweeps and clusters: sweeps.md
  - Recordings (Rerun): recordings.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - API:
      - hopper_rl.oracle: api/oracle.md
      - hopper_rl.env: api/env.md
      - hopper_rl.terrain: api/terrain.md
