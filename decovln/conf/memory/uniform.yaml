# K frames evenly spaced over the history (StreamVLN's slow-memory sampling).
name: uniform
k: 8
recent_window: 4
