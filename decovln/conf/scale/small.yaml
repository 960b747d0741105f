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
eval:
  num_episodes: 100        # the main job: 100 of val_unseen's 300 episodes, round robin over its 20 houses
                           #   (conf/experiment/* evaluate all 300)
sft:
  inflection_weight: 3.2   # VLN-CE's weight on actions that differ from the previous one: the learning bench's
                           #   vlm + AMR at seed 1 went SR 17 -> 31, and reads its instruction (swapped: 18)
  select_episodes: 100     # keep the packaged base or its one-pass fine-tuning, whichever succeeds more on up to 100
                           #   episodes of the held-out houses (the learning bench: it kept the base at seeds 0, 1)
  optim:
    freeze_vision: true
