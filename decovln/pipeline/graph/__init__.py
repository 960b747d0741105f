"""The artifact graph: every cached result of the framework, one module per artifact, which holds
its key, its build and what reads it back (the episodes of a split, the samples of the demos, of the
correction data and of the QA set).

    episodes ──► encoder ──► demos ──► sft ──► correction (round i) ──► ecf (round i)
        │                               ▲          ▲                       ▲
        └───────────────────────────────┴── vlqa ──┴───────────────────────┘
    policy = eval.checkpoint | ecf | sft      eval = policy × memory × episodes
    (``selection``: sft's choice between its starting and fine-tuned weights, ``sft.select_episodes``)

Each module has the same two functions: ``key(cfg)``, the exact config that determines the artifact
(its cache folder is ``<cache>/<stage>/<hash(key)>``), and ``artifact(cfg, ctx)``, which builds it
atomically when it is missing (once, under a lock) and returns its folder. A module imports only
the modules upstream of it (``tests/core/test_imports.py``); stages (``decovln.pipeline.stages``)
are thin commands over these that print and log. Nothing else decides what is cached.
"""
