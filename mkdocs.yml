# The documentation site: `make docs` builds it with --strict (a broken link or a missing page
# fails the build) into site/; `.ci/run` builds it on every submission.
site_name: culvert-vision
site_description: Language-in-the-loop robotic inspection of culverts
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - VLM backends: vlm-backends.md
  - On a real robot: real-robot.md
  - ROS 2: ros2.md
  - Condition coding: condition-coding.md
  - The archive: archive.md
  - Repeat inspections: repeat-inspections.md
  - On real photographs: real-photographs.md
  - Field time: field-time.md
  - Coverage and the rig study: coverage.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - Design notes: design-notes.md
  - API reference:
      - reference/index.md
      - Geometry: reference/geometry.md
      - Planning: reference/planning.md
      - Perception: reference/perception.md
      - Mission: reference/mission.md
      - Ports and types: reference/core.md
      - Run folder: reference/runfolder.md
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
validation:
  links: {not_found: warn, anchors: warn, absolute_links: warn, unrecognized_links: warn}
