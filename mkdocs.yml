site_name: Stewart platform, model to verified C
site_description: A Stewart platform model turned into verified C estimation and control code
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  font: false          # no Google Fonts: the site builds and reads offline

# every doubtful link is a warning, and strict makes a warning an error
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

hooks:
  - docs/hooks.py      # reference pages made from the sources at build time

exclude_docs: |
  hooks.py

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true

nav:
  - Home: index.md
  - Guides:
      - Parameters: guides/parameters.md
      - Simulation: guides/simulation.md
      - Faults and studies: guides/faults.md
      - Loop analysis and design: guides/analysis.md
      - The lab study: lab.md
      - Real legs and identification: guides/legs.md
      - Kinematic calibration: calibration.md
      - The board and its deployment: guides/board.md
      - First power-up: first-power-up.md
      - The operator HMI: guides/hmi.md
      - HMI security: hmi.md
      - The link: guides/link.md
      - The plant as an FMU: guides/fmu.md
  - Reference:
      - C API: reference/c-api.md
      - Generated files: reference/generated-files.md
      - Generated functions: reference/functions.md
      - The parameter file: reference/parameters.md
      - CLI and exit codes: reference/cli.md
      - Status codes: reference/status-codes.md
      - Link layouts: reference/link-layouts.md
      - Link protocol: link.md
  - Design:
      - Model: design/model.md
      - Estimator: design/estimator.md
      - Controller: design/controller.md
      - Supervisor: design/supervisor.md
  - Results:
      - Overview: results/index.md
      - Paper figures and scenarios: results/paper.md
      - Faults and mismatch: results/faults.md
      - Monte Carlo: results/monte-carlo.md
      - Drive and legs: results/drive.md
      - Identification: results/identification.md
      - Speed: results/speed.md
      - Latency: results/latency.md
      - Board against the simulation: results/board.md
