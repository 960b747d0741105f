budget: 1000
round_episodes: 32
max_pairs_per_episode: 20   # without a cap 8 stalled episodes gave 1,000 pairs, 88 % of them 'turn left x4'
vlqa_frames_per_scene: 20
probe_samples: 64
trainer:
  max_epochs: 1           # one pass over the mixture, as SFT over the demos
lr_scale: 0.25            # a quarter of the SFT's rates: at the SFT's own, one pass over 1,000 pairs cost the
                          #   learning bench's vlm + AMR 3.0 points of SR over seeds 0-2 (31.3 -> 28.3); at a
                          #   quarter it gains 0.3 (31.7: 26 / 34 / 35), at a tenth 1.3 (32.7: 18 / 39 / 41)
