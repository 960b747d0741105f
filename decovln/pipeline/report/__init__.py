"""The table of a sweep: the jobs of a sweep directory gathered into one results table.

``task=report sweep=<dir>`` and the multirun callback (``SweepReport``, ``hydra.callbacks``) do the
same: ``spec`` (what an experiment declares in its ``report:`` block), ``sweep`` (the declared grid
and the jobs found in the directory), ``table`` (cells over seeds, paired differences, verdicts),
``render`` and ``figure`` (results.md / results.csv / PNG), ``make`` (all of it, and the wandb
summary run).
"""
