"""What the memory plan (``decovln.pipeline.training.plan``) needs to know of a policy's model, from its
config alone: parameters per module and the layer stacks its tokens pass through
(``TrainablePolicy.model_shape`` builds it on the meta device)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stack:
    """A stack of identical layers that every token of a training sample passes through."""

    name: str
    layers: int
    tokens: int   # tokens through the stack per training sample
    hidden: int   # values a token enters a layer with (what a checkpointed layer keeps)
    stored: int   # values a token keeps per layer for the backward pass, without checkpointing
    vision: bool = False  # the vision tower's (no activations kept when sft.optim.freeze_vision caches its features)


@dataclass(frozen=True)
class ModelShape:
    """What the plan needs to know of a policy's model, from its config alone."""

    parts: dict[str, int]  # parameters per module, in print order; they add up to the model's
    vision: int            # parameters of the vision tower (what sft.optim.freeze_vision freezes)
    frozen: int            # parameters of the vision tower the policy never trains (layers after its feature layer)
    largest_unit: int      # parameters of the largest of the policy's shard units
    root: int              # parameters in no shard unit
    weight_bytes: int      # bytes of one weight in the policy's dtype
    stacks: tuple[Stack, ...]
    logits: int            # vocabulary size times the labelled positions of one sample
    sample_tokens: int     # the language model's tokens of one training sample
    sample: str            # what one training sample is, and what its tokens are made of
    packed: bool           # a sample is a stream-packed episode (batched by sft.sequence_batch_size)

    @property
    def total(self) -> int:
        return sum(self.parts.values())
