site_name: mfpt-jax
site_description: Goal-directed tabular reinforcement learning guided by mean first passage times, in JAX
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Design: design.md
  - API reference: api.md
theme:
  name: mkdocs
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Types come from the signatures; several Args entries name two
            # parameters at once ("start, goal: ...").
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
