# SLURM through submitit (hydra-submitit-launcher): one SLURM job per point of the sweep, as many
# tasks and GPUs per node as the trainer's devices (Lightning reads the ranks from SLURM). The paper
# scale trains sharded (trainer=fsdp: the 7B model's weights, gradients and AdamW state do not fit one
# 80 GB GPU under trainer=ddp; `python -m decovln task=plan ...` with the same options prints the plan):
#   python -m decovln -m +experiment=ablation_tau hydra/launcher=slurm scale=paper policy=llava_video_7b \
#       trainer=fsdp trainer.devices=8 trainer.num_nodes=1 hydra.launcher.partition=<partition>
# trainer=ddp stays for models that fit one GPU (a task whose plan does not fit stops at start-up).
# The jobs share runs/cache (put paths.runs on a shared file system); the multirun's callback makes
# the table on the submitting machine when the last job has returned.
defaults:
  - submitit_slurm

nodes: ${trainer.num_nodes}
gpus_per_node: ${trainer.devices}
tasks_per_node: ${trainer.devices}
cpus_per_task: 10
mem_gb: 480
timeout_min: 4320        # 3 days: SFT and ECF of the 7B model at the paper's data sizes
partition: null
