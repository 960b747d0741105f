"""DecoVLN: streaming Vision-and-Language Navigation as a plugin-based experiment framework."""

__version__ = "0.1.0"
