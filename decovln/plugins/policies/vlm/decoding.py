"""Constrained greedy decoding of the ``vlm`` policy's answer: only action phrases, with a KV cache."""

from __future__ import annotations

import torch

from decovln.plugins.policies.vlm.prompt import AnswerTrie


def positions(attention_mask: torch.Tensor) -> torch.Tensor:
    """Position ids of a left-padded batch (0 at each row's first real token)."""
    return (attention_mask.cumsum(-1) - 1).clamp(min=0)


def greedy_answers(model: torch.nn.Module, trie: AnswerTrie, end_id: int, embeds: torch.Tensor,
                   mask: torch.Tensor) -> list[list[int]]:
    """Greedy decoding constrained to the answer trie, with a KV cache.

    The model is consulted only where the trie branches: a token the trie forces (the rest of
    an action phrase, a separator) is appended without a decision, and consecutive forced
    tokens are fed in one forward pass; tokens after which nothing is left to decide are never
    fed. The answers equal those of token-by-token greedy decoding.
    """
    position_ids = positions(mask)
    out = model(inputs_embeds=embeds, attention_mask=mask, position_ids=position_ids, use_cache=True, logits_to_keep=1)
    nodes, answers = [0] * len(embeds), [[] for _ in embeds]
    queued: list[list[int]] = [[] for _ in embeds]  # decided tokens the model has not read yet
    last = position_ids[:, -1:]
    while True:
        logits = out.logits[:, -1].float().cpu()
        for b in range(len(nodes)):
            if queued[b] or trie.is_leaf(nodes[b]):
                continue
            chain, nodes[b] = trie.choose(nodes[b], logits[b])
            answers[b].extend(chain)
            if not trie.is_leaf(nodes[b]):
                queued[b] = chain
        pending = [len(q) for q in queued if q]
        if not pending:
            return answers
        width = min(pending)
        step = [q[:width] if q else [end_id] * width for q in queued]
        queued = [q[width:] for q in queued]
        mask = torch.cat([mask, mask.new_ones(len(mask), width)], dim=1)
        offsets = torch.arange(1, width + 1, device=last.device)[None]
        next_embeds = model.get_input_embeddings()(torch.tensor(step, device=embeds.device))
        out = model(inputs_embeds=next_embeds, attention_mask=mask, position_ids=last + offsets,
                    cache=out.cache, use_cache=True, logits_to_keep=1)
        last = last + width
