"""``vlm``: a LLaVA-style VLM (SigLIP vision tower + Qwen2 language model) emitting action chunks."""

from decovln.plugins.policies.vlm.policy import VLMPolicy

__all__ = ["VLMPolicy"]
