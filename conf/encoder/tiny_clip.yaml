name: tiny_clip
