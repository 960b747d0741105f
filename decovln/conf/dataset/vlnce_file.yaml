# Real VLN-CE episode files (R2R-CE / RxR-CE); num_episodes caps each split (null: all episodes).
name: vlnce_file
seed: ${seed}
path_template: data/datasets/R2R_VLNCE_v1-3_preprocessed/{split}/{split}.json.gz
# an episode that cannot be scored (goal outside the house or unreachable, start off the navigable
# area, empty instruction): error (name it and stop) or skip (drop it, warn with the count)
invalid: error
num_episodes:
  train: null
  val_seen: null
  val_unseen: null
