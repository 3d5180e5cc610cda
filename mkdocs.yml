# The docs site: the pages of docs/ and API pages rendered from the docstrings.
# Build it with `python -m pip install -e ".[docs]" && mkdocs build --strict`
# (`.ci/run` does, into a temporary directory); `mkdocs serve` shows it while you edit.
site_name: wmrjax
site_description: >-
  A differentiable JAX simulator and gain auto-tuner for a differential-drive robot with
  wheel slip.
strict: true  # a warning (a broken link or anchor, a docstring griffe cannot read) fails the build
watch: [wmrjax, tuning]  # `mkdocs serve` rebuilds when a docstring changes

theme:
  name: material
  features:
    - navigation.sections  # the API groups as sections in the sidebar
    - navigation.top
    - toc.follow
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

# mkdocs 1.6's link checks, all as warnings (so errors under strict): a page missing from
# the nav, a link to a file or a heading that does not exist.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - attr_list
  - md_in_html
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences:
      relaxed_headers: true  # a fence's own words (```python continues=README.md, read by
                             # tests/test_doc_blocks.py) must not turn it into text
  # docs/*.md are also read on GitHub (CommonMark); these two make Python-Markdown read
  # their lists the same way: a list right after a paragraph line, and lists nested by
  # 2 spaces (docs/model.md)
  - mdx_breakless_lists
  - mdx_truly_sane_lists:
      nested_indent: 2

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]  # wmrjax and tuning from the checkout, as `pip install -e .` has them
          options:
            # `**Arguments:**`, `**Returns:**` and prose are plain Markdown to the Google
            # parser; it reads `Attributes:` as a table, and a documented parameter that the
            # signature lacks is a warning
            docstring_style: google
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            heading_level: 2
            members_order: source
            show_if_no_docstring: false  # a class's fields are in its docstring, not one by one
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            merge_init_into_class: true  # ParamSpace(default, domains): the signature on the class
            # private names stay out; of the dunders, __call__ (what a controller, plant or
            # saturation is) stays, __post_init__ (argument checks) does not
            filters: ["!^_[^_]", "!^__post_init__$"]

nav:
  - Home: index.md
  - Guide:
      - Using the library: usage.md
      - Your own controller, plant or motor: extending.md
      - The tuner: tuner.md
      - The model: model.md
      - Worst case and certificates: worst_case.md
      - A real robot: robot.md
      - Identification on unlike logs: identification.md
      - Performance: performance.md
      - Architecture: architecture.md
  - API:
      - Model: api/model.md
      - Control: api/control.md
      - Simulation: api/simulation.md
      - Search: api/search.md
      - Identification and I/O: api/io.md
      - The tuner: api/tuning.md
