"""Image-text encoders: tiny_clip (trained here) and hf (hub CLIP / SigLIP checkpoints)."""
