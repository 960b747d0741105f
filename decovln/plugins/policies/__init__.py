"""Policies: ``vlm`` (LLaVA-style action-chunk VLM) and the reference rows ``expert``, ``random``,
``forward``."""
