# The main job: every stage (cached), then each row evaluated on eval.split and tabulated.
# A row is a label and the overrides that make it, applied after the command line's own.
name: pipeline
baseline: forward-until-collision   # the row every row's SR and SPL are compared with, paired by episode (null: none)
rows:
  random: [policy=random]
  forward-until-collision: [policy=forward]
  seq2seq (RGB-D): [policy=seq2seq, memory=recent, trainer.max_epochs=20]   # VLN-CE-style reference; ignores memory
  vlm + uniform: [policy=vlm, memory=uniform]
  vlm + AMR: [policy=vlm, memory=amr]
  AMR + CF: [policy=vlm, memory=amr, correction=trust_region]
  expert (upper bound): [policy=expert]
