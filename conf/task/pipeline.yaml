# The main job: every stage (cached), then each row evaluated on eval.split and tabulated.
# A row is a label and the overrides that make it, applied after the command line's own.
name: pipeline
rows:
  random: [policy=random]
  forward-until-collision: [policy=forward]
  vlm + uniform: [policy=vlm, memory=uniform]
  vlm + AMR: [policy=vlm, memory=amr]
  AMR + CF: [policy=vlm, memory=amr, correction=trust_region]
  expert (upper bound): [policy=expert]
