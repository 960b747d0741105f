# task=pipeline without the main job's rows: an experiment lists its own (`task.rows`, label ->
# overrides) and names the row the others are compared with (`task.baseline`, or null).
name: pipeline
baseline: null
rows: {}
