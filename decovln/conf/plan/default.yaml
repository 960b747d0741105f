# The memory plan of a fit (task=plan prints it; decovln/pipeline/training/plan.py). A task that trains the
# policy on GPUs stops at start-up, before any download, when its plan exceeds one GPU's memory.
gpu_memory_gb: 80        # one GPU's memory (the paper's 80 GB GPUs); null: no check, the plan prints no verdict
reserve_gb: 6            # of it, what the model cannot use: CUDA context, communication buffers, allocator fragmentation
episode_steps: 100       # steps of one stream-packed training episode (policy.packing=true: a sample is a whole episode)
