"""``vlm``: a LLaVA-style VLM (SigLIP vision tower + Qwen2 language model) emitting action chunks:
the per-decision prompt (``VLMPolicy``) and its stream-packed sibling (``PackedVLMPolicy``)."""

from decovln.plugins.policies.vlm.packed_policy import PackedVLMPolicy
from decovln.plugins.policies.vlm.policy import VLMPolicy

__all__ = ["PackedVLMPolicy", "VLMPolicy"]
