# LLaVA-style VLM (SigLIP vision tower + Qwen2 LM) trained here from a tiny config.
# The sft stage builds it with POLICIES.build(cfg.policy, corpus=<instruction texts>) (the tokenizer
# is trained on them); eval loads the saved directory with POLICIES.build(cfg.policy, pretrained=<dir>).
defaults:
  - _self_
  - /sizes/vlm@_here_: ${scale}   # per-scale numbers: conf/sizes/vlm/<scale>.yaml

name: vlm
pretrained: null         # a folder or hub name of a transformers LLaVA checkpoint, or base:<name> (decovln/bases)
vocabulary: words        # words | symbols (action text of the answers)
pool: 1                  # memory frames pooled to ceil(grid/pool)^2 tokens
history: 0               # the last N executed actions shown in the prompt (0: none)
instruction_position: before  # before the visual context (the paper) | after it, last before the answer
max_instruction_tokens: 512  # longer instructions are cut (with a warning naming how many tokens)
instruction_loss: 0.0    # weight of next-token prediction on the instruction beside the answer loss (training only)
history_dropout: 0.0     # training only, packing=true: the probability that a decision is trained without the executed
                         #   actions it reads (its history), so that it learns from instruction and frames
instruction_contrast: 0.0  # training only, packing=true: weight of a counterfactual-instruction term: each episode of a
                         #   batch also runs with another episode's instruction and every decision's expert answer is
                         #   pushed to be likelier with its own, -log sigmoid(log p_own - log p_swapped) (needs
                         #   sft.sequence_batch_size >= 2; a batch of one episode has no swapped row)
packing: false           # true: stream-packed, one sequence per episode supervises every step's decision, the memory
                         #   selection is the attention mask, each frame's keys are computed once (vlm/packing.py);
                         #   false: the paper's per-decision prompt. Set per scale in conf/sizes/vlm/
vision_init: encoder     # the vision tower starts from the pipeline's pretrained encoder (as LLaVA's from
                         #   SigLIP), or from a CLIP/SigLIP checkpoint (folder or hub name): its sizes win
                         #   over image_size..vision_heads; null: a fresh SigLIP tower of those sizes
image_size: 64
patch_size: 8            # (image_size/patch_size)^2 visual tokens per frame
vision_hidden: 128
vision_layers: 2
vision_heads: 4
text_hidden: 256
text_layers: 4
text_heads: 4
text_kv_heads: 2
tokenizer_vocab_size: 1000
image_mean: [0.5, 0.5, 0.5]
image_std: [0.5, 0.5, 0.5]
dtype: float32           # float32 | bfloat16 | float16
device: auto             # auto (cuda if available: cuda:<local rank> in a data-parallel job) | cpu | cuda | cuda:N
seed: ${train_seed}
