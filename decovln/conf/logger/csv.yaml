# Metrics and tables as CSV files under runs/csv/<experiment>/<task>.
name: csv
save_dir: ${paths.runs}/csv
experiment: ${experiment_name}
version: ${task.name}
