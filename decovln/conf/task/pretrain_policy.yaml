# Build a packaged VLM base that scale=small's `vlm` can start from (policy.pretrained=base:<base>):
# the sft stage on `recipe` (overrides over this run's scale), exported into decovln/bases/<base>.
#   python -m decovln task=pretrain_policy task.base=vlm_small_weighted      # about 110 min on 2 CPU cores; cached like any SFT
#   python -m decovln task=pretrain_policy task.base=vlm_small_weighted_10   # 64 min on an AVX512 machine
#   python -m decovln task=pretrain_policy task.base=vlm_small_contrast_05   # scale=small's: 32 min more
# Each recipe is a world the main job never sees (seed 1000: other houses, episodes and DART noise),
# 3x its houses and episodes and 5 stream-packed passes, 2 for the contrast recipes (a decision at every
# expert step: 120,707 a pass); uniform memory, so no memory strategy of the main table fine-tunes from a base trained on
# its own selections. A recipe with policy.pretrained=base:<name> continues that base instead of
# starting from scratch; when that base is not packaged, build it first (its own task.base). Packaged in
# decovln/bases/: scale=small's base (vlm_small_contrast_05) and the one the checked-in tables at the
# ten-pass recipe ran (vlm_small_weighted_10); the others are their recipes here. Every recipe is
# `common` followed by its own overrides.
name: pretrain_policy
base: vlm_small_contrast_05   # the base to build: one of `recipes` (or any name, with task.recipe given)
output: null        # a folder to write instead of decovln/bases/<base>
common:             # every recipe's first overrides: a world of its own, 3x the main job's houses and demos, packed
  - policy=vlm
  - memory=uniform
  - seed=1000
  - simulator.num_train_scenes=150
  - dataset.num_episodes.train=3000
  - simulator.num_val_unseen_scenes=6      # the world's val_unseen as scale=small's was when the bases were
  - dataset.num_episodes.val_unseen=100    #   built (it enters the episodes' and the encoder's keys)
  - policy.packing=true
  - trainer.precision=32-true              # the bases were trained in float32, before precision: auto
recipe: ${task.recipes.${task.base}}   # the overrides after `common` (task.common=[]: none): its entry in `recipes` by default
recipes:
  vlm_small:        # scale=small's base 2026-12-18 to 12-22: unweighted (small's inflection weight 3.2 came after it)
    - trainer.max_epochs=5
    - sft.inflection_weight=1.0
  vlm_small_weighted:   # scale=small's base 2026-12-22 to 12-24: the same with VLN-CE's inflection weight, as small's SFT uses it
    - trainer.max_epochs=5
    - sft.inflection_weight=3.2
  vlm_small_weighted_10:   # scale=small's base 2026-12-24 to 12-25: vlm_small_weighted continued 5 more passes on its world (10 in all; the schedule restarts)
    - trainer.max_epochs=5
    - sft.inflection_weight=3.2
    - policy.pretrained=base:vlm_small_weighted
    - sft.select_episodes=0   # no closed-loop choice: a base is judged by its held-out houses (base.json)
  vlm_small_contrast:   # a probe, no scale's base: vlm_small_weighted_10 continued 2 passes with the
                        #   counterfactual-instruction term (12 in all; 46 min on an AVX512 machine; docs/learning_log.md, 2026-12-24)
    - trainer.max_epochs=2
    - sft.inflection_weight=3.2
    - policy.pretrained=base:vlm_small_weighted_10
    - policy.instruction_contrast=1.0
    - sft.select_episodes=0
  vlm_small_contrast_05:   # scale=small's base: the same with half the term's weight (32 min on an AVX512 machine;
                           #   docs/learning_log.md, 2026-12-24, eighth session, and 2026-12-25)
    - trainer.max_epochs=2
    - sft.inflection_weight=3.2
    - policy.pretrained=base:vlm_small_weighted_10
    - policy.instruction_contrast=0.5
    - sft.select_episodes=0
