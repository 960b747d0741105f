# @package _global_
# The default main job: at most 30 minutes on a 2-core CPU. Plugin sizes: conf/sizes/<plugin>/small.yaml.
# The VLM's vision tower (the pretrained tiny_clip, which learned depth from RGB) is frozen and every
# demo frame goes through it once before SFT, so the minutes buy language-model steps; DART-perturbed
# demos show the states a learned policy drifts into; one epoch over samples at the chunk boundaries.
scale_name: small
trainer:
  max_epochs: 1
collect:
  noise: 0.1
  noise_length: 3
sft:
  inflection_weight: 3.2   # VLN-CE's weight on actions that differ from the previous one: the learning bench's
                           #   vlm + AMR at seed 1 went SR 17 -> 31, and reads its instruction (swapped: 18)
  sequence_batch_size: 1   # one episode a batch (900 optimizer steps a pass, not 450; the same minutes): the learning
                           #   bench's vlm + AMR over seeds 0/1/2 went SR 21/31/29 -> 28/27/31 (paired +1.7 [-4.3, +7.3])
  optim:
    freeze_vision: true
