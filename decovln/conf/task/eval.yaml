# Evaluate the configured policy + memory (options: the `eval` group, e.g. eval.shard=1/4).
name: eval
