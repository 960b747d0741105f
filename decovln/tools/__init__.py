"""Tools that read a checkout's jobs and configs: the docs site's page generators and the analyses
the learning log and the experiment notes cite. Each runs as ``python -m decovln.tools.<name>``
from the repository root (``--help`` says what it takes):

* page generators: ``gen_config_reference`` (``docs/reference/config.md`` from ``conf/``),
  ``gen_experiments`` (``docs/experiments/*.md`` from ``runs/sweeps/``), ``readme_table`` (the
  README's main table from a job folder); each has ``--check``;
* analyses: ``compare_jobs``, ``rows_differ``, ``swap_gap``, ``selection_margins``,
  ``probe_first_chunk``, ``dm_reference``, ``voxel_pruning``, ``learning_curve``.
"""
