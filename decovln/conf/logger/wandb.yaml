# wandb run per job: offline unless you set mode (or WANDB_MODE); `wandb sync` uploads later.
name: wandb
project: decovln
mode: offline
save_dir: ${paths.runs}
group: ${experiment_name}
job_type: ${task.name}
run_name: null
