site_name: panogeo
site_description: Differentiable, batched JAX geometry for equirectangular panoramas
docs_dir: docs
validation:
  links:
    anchors: warn  # a link to a missing heading fails the strict build
exclude_docs: |
  *.py
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
nav:
  - Home: index.md
  - The PAP pipeline:
      - The pipeline, stage by stage: pipeline.md
      - From the paper to the code: paper-to-code.md
      - Presets: presets.md
      - Following the object out of the view: follow-mask.md
      - Methods (the paper's baselines): methods.md
      - Backends: backends.md
  - Evaluation and data:
      - Evaluation: evaluation.md
      - Building a dataset: datasets.md
      - The data engine: data-engine.md
  - panogeo:
      - panogeo in five minutes: panogeo.md
      - Inside other panoramic projects: interop.md
  - Coming from:
      - py360convert: coming-from-py360convert.md
      - pytorch360convert: coming-from-pytorch360convert.md
      - equilib: coming-from-equilib.md
  - PyTorch: torch.md
  - OpenCV and OpenGL frames: frames.md
  - API reference:
      - Cameras and rotations: api/cameras.md
      - Views and sampling: api/views.md
      - Back-projection and windows: api/backprojection.md
      - Cubemaps and rotation: api/cubemap.md
      - Fitting cameras: api/fitting.md
      - Regions and planning: api/regions.md
      - Masks: api/masks.md
      - Spherical boxes (BFoV): api/bfov.md
      - Spherical coordinates: api/spherical.md
      - Conventions: api/conventions.md
      - Peers: api/peers.md
      - Frames: api/frames.md
      - panogeo.torch: api/torch.md
      - Modules (io, tiles, compile cache): api/modules.md
  - Project:
      - Tests and benchmarks: testing.md
      - Benchmark results: results.md
      - Where things live: layout.md
