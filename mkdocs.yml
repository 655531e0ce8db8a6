site_name: ev3drive
site_description: The EV3 drive-wheel modelling and control lab in Python, without MATLAB.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy]
  font: false
hooks:
  - docs/hooks/ev3drive_hook.py
exclude_docs: |
  hooks/
  make_figures.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
nav:
  - Home: index.md
  - Install: install.md
  - User guide:
      - The lab, end to end: guide/index.md
      - Your lab: guide/lab.md
      - Identification: guide/identification.md
      - Open-loop control: guide/open-loop.md
      - Feedback control: guide/feedback.md
      - Validation: guide/validation.md
      - The report: guide/report.md
      - Python: guide/python.md
      - Beyond P: guide/beyond.md
      - Certificates over a population: guide/certificates.md
      - Your real motor: guide/real-robot.md
      - The brick in the loop: guide/brick.md
      - The studio: guide/studio.md
      - Files: guide/files.md
      - Conventions: guide/conventions.md
      - When ev3drive refuses: guide/refusals.md
  - Guides:
      - Student: users/student.md
      - Instructor: users/instructor.md
      - EV3 owner: users/ev3-owner.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - How it works:
      - The robot's physics: how-it-works/physics.md
      - The engine: how-it-works/engine.md
      - The sampled loop: how-it-works/sampled-loop.md
      - Certificates: how-it-works/certificates.md
  - Contributing: contributing/index.md
  - Benchmarks:
      - Method and targets: benchmarks/index.md
      - Latest results: benchmarks/results.md
  - Changelog: changelog.md
