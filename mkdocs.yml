site_name: DecoVLN
site_description: A plugin-based, runnable framework for streaming Vision-and-Language Navigation (DecoVLN, CVPR 2026)
docs_dir: docs
strict: true
exclude_docs: |
  experiments/notes/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: false
            members_order: source
            docstring_style: google
            show_if_no_docstring: false
            heading_level: 3

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Getting started: index.md
  - Concepts: concepts.md
  - Writing a plugin: plugins.md
  - Configuration reference: reference/config.md
  - The protocol behind a verdict: protocol.md
  - Glossary: glossary.md
  - Experiments:
      - experiments/index.md
      - main_results: experiments/main_results.md
      - ablation_modules: experiments/ablation_modules.md
      - ablation_k: experiments/ablation_k.md
      - ablation_memory_weights: experiments/ablation_memory_weights.md
      - ablation_tau: experiments/ablation_tau.md
      - compare_dagger: experiments/compare_dagger.md
      - compare_dagger_vlm: experiments/compare_dagger_vlm.md
      - compare_streamvln: experiments/compare_streamvln.md
      - long_horizon: experiments/long_horizon.md
  - Learning log: learning_log.md
  - Deployment: deployment.md
  - Benchmarks and reliability: benchmarks.md
  - API: api.md
