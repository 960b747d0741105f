"""The artifact graph and what runs it: each artifact's key and build (``graph``), the ``task=``
commands over it (``stages``), the cache (``cache``), the config (``config``), training
(``training``) and the sweep table (``report``).

The pipeline imports ``decovln.core`` and reaches plugins only through registries; it never imports
``decovln.serve`` (deployment builds on the pipeline, one way).
"""
