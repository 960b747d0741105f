# Build the packaged VLM base that scale=small's `vlm` starts from (policy.pretrained=base:<base>):
# the sft stage on `recipe` (overrides over this run's scale), exported into decovln/bases/<base>.
#   python -m decovln task=pretrain_policy        # about 90 min on 2 CPU cores; cached like any SFT
# The recipe is a world the main job never sees (seed 1000: other houses, episodes and DART noise),
# 3x its houses and episodes and 5 stream-packed passes (a decision at every expert step: 120,707 a
# pass); uniform memory, so no memory strategy of the main table fine-tunes from a base trained on
# its own selections.
name: pretrain_policy
base: vlm_small
output: null        # a folder to write instead of decovln/bases/<base>
recipe:
  - policy=vlm
  - memory=uniform
  - seed=1000
  - simulator.num_train_scenes=150
  - dataset.num_episodes.train=3000
  - trainer.max_epochs=5
  - policy.packing=true
  - sft.inflection_weight=1.0   # the shipped base was trained unweighted (small's 3.2 came after it)
