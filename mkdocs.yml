site_name: symcal
site_description: Closed-form geometric error models and exact identifiability for calibrating parallel manipulators
docs_dir: docs
theme:
  name: mkdocs
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
markdown_extensions:
  - tables
  - toc:
      permalink: false
nav:
  - Home: index.md
  - User guide:
      - Analysing a mechanism: guide/analysis.md
      - LaTeX tables: guide/tables.md
      - Kinematics and the generated module: guide/emission.md
      - Calibrating a machine: guide/calibration.md
      - Serial robots and URDF: guide/serial.md
      - Beyond the paper's family: guide/beyond.md
      - Notebooks: guide/notebooks.md
  - Reference:
      - Spec format (TOML): reference/spec.md
      - Data format (CSV): reference/data.md
      - JSON report: reference/report-json.md
      - calibration.json: reference/calibration-json.md
      - Generated-module API: reference/module-api.md
      - Errors, exit codes, budget: reference/errors.md
      - Conventions: reference/conventions.md
  - Design:
      - Architecture: design/architecture.md
      - Exact decisions: design/exact.md
      - Eq. (18) and the true rank: design/eq18.md
      - Printed digits: design/digits.md
      - Known limits: design/limits.md
