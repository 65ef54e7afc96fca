site_name: cotograsp-gym
site_description: Contact-topology-conditioned dexterous grasping in MuJoCo, a benchmark and planner library
docs_dir: docs
# build/ is ignored by git; the API link tree of docs/hooks/api_tree.py lives there too
site_dir: build/site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

# builds build/api_src (the folders at their import paths) and adds the figures the pages show
hooks:
  - docs/hooks/api_tree.py

exclude_docs: |
  hooks/

markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

# every broken link, missing anchor or page left out of the nav is a warning, and strict
# mode makes a warning fail the build
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # the link tree in which planners/, benchmarks/, hands/ and objects/ sit at their
          # import paths (cotograsp_gym.planners, ...): griffe reads it without importing
          paths: [build/api_src]
          options:
            # Args / Returns / Attributes sections; a parameter named there without a type
            # annotation in the code is fine (types are in the prose where they matter)
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Layout: layout.md
  - The environment: environment.md
  - Score your grasps:
      - Scoring a grasp file: score_your_grasps.md
      - The grasp file format: grasp_format.md
      - Frames and joints against other formats: conventions.md
      - Robot export (lift waypoints): robot_export.md
  - Objects:
      - The object sets: objects.md
      - Outside and pre-decomposed objects: objects_outside.md
      - Mesh repair: mesh_repair.md
  - Hands: hands.md
  - Planners:
      - The planners: planners.md
      - Write a planner: write_a_planner.md
  - The harness and reports: harness.md
  - Results and record layouts: results.md
  - Bad input: bad_input.md
  - Reproducing the paper: reproducing.md
  - Speed: speed.md
  - Sources: sources.md
  - Changelog: changelog.md
  - API:
      - Core: api/core.md
      - Environments: api/envs.md
      - Simulation: api/sim.md
      - Hands: api/hands.md
      - Objects: api/objects.md
      - Records and metrics: api/metrics.md
      - Planners: api/planners.md
      - Benchmarks: api/benchmarks.md
