num_episodes:
  train: 400
  val_seen: 50
  val_unseen: 300   # 15 a house; the main job evaluates 100 of them across all houses (scale/small.yaml), experiments all
