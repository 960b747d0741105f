# Train the trainable encoder (tiny_clip) on simulator frame/caption pairs; report text→frame retrieval.
name: pretrain_encoder
force: false   # retrain even if the artifact for this config exists
