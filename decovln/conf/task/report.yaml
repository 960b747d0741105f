# The table of a sweep directory: `python -m decovln task=report sweep=<dir>` (the multirun's
# callback makes the same table when a sweep ends). Writes results.md, results.csv and, for a figure,
# results.png into <dir>, prints it and logs one summary run in the experiment's wandb group.
name: report
