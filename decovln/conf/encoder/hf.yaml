# A hub CLIP / SigLIP checkpoint (hub id or local save_pretrained directory), e.g.
# encoder=hf encoder.model=google/siglip-base-patch16-224
name: hf
model: openai/clip-vit-base-patch32
device: cpu
batch_size: 64
max_text_length: 64
