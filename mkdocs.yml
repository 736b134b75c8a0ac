site_name: orthodem
site_description: DEM modelling of orthotropic elastic solids with Warp kernels
docs_dir: docs
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The method: method.md
  - Guides:
      - Running studies: guides/studies.md
      - The service: guides/service.md
      - Calibration and the search: guides/calibration.md
      - The nine constants and wider specimens: guides/constants.md
      - Reading warnings: guides/warnings.md
  - Reference:
      - Study spec: reference/spec.md
      - Result: reference/result.md
      - HTTP API: reference/http.md
      - Command line: reference/cli.md
      - Files: reference/files.md
      - Limits of a spec: reference/limits.md
  - Design:
      - How it computes: design/computation.md
      - Repository layout: design/layout.md
      - Known limits: design/known-limits.md
  - Measurements:
      - Overview: measurements/index.md
      - Accuracy and the certificate: measurements/accuracy.md
      - The paper's results: measurements/paper.md
      - Packings and the specimen space: measurements/specimens.md
      - The search and Sitka spruce: measurements/search.md
      - CPU performance: measurements/cpu.md
      - GPU performance: measurements/gpu.md
  - Internals:
      - Kernels: internals/kernels.md
      - Study code: internals/study.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
