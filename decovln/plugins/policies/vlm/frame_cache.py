"""The ``vlm`` policy's visual-token cache: projected tokens per ``(episode_id, frame t)``.

No frame is encoded twice, also when an episode sits out a call (the loop asks only the slots whose
chunk is used up); a frame older than the recent window is kept pooled only. ``end_episode`` and
``clear`` evict, and so does ``tokens_for`` for an episode whose ``t`` went back (a new run of the
same episode) and for frames the loop no longer holds (``PolicyContext.held_frames``), so the cache
of a bounded memory strategy stays flat in episode length.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from decovln.core.interfaces import PolicyContext

Key = tuple[str, int]


def check_context(c: PolicyContext) -> None:
    """A context the ``vlm`` can read: a recent window, and one token-mask row per memory frame."""
    if not c.recent:
        raise ValueError(f"policy 'vlm': episode {c.episode.episode_id} t={c.t}: context.recent is empty")
    if c.memory_token_mask is not None and len(c.memory_token_mask) != len(c.memory):
        raise ValueError(f"policy 'vlm': memory_token_mask has {len(c.memory_token_mask)} rows for {len(c.memory)} frames")


class FrameTokenCache:
    """``encode``: uint8 frames ``[N, H, W, 3]`` -> tokens ``[N, tokens, D]``; ``pool``: one frame's
    tokens -> its pooled memory tokens; ``memory_keep``: a memory frame's token-mask row -> the
    boolean keep mask of its pooled tokens."""

    def __init__(self, encode: Callable[[torch.Tensor], torch.Tensor], pool: Callable[[torch.Tensor], torch.Tensor],
                 memory_keep: Callable[[np.ndarray | None], torch.Tensor]) -> None:
        self.encode, self.pool, self.memory_keep = encode, pool, memory_keep
        self.tokens: dict[Key, torch.Tensor] = {}
        self.pooled: set[Key] = set()
        self.last_t: dict[str, int] = {}

    def tokens_for(self, contexts: Sequence[PolicyContext]) -> list[list[torch.Tensor]]:
        """Per context: memory frames' kept tokens, then recent frames' tokens (prompt order)."""
        for c in contexts:
            if c.t < self.last_t.get(c.episode.episode_id, -1):
                self.end_episode(c.episode.episode_id)
            self.last_t[c.episode.episode_id] = c.t
            if c.held_frames is not None:
                self.forget(c.episode.episode_id, c.held_frames)
        missing: dict[tuple[str, int], np.ndarray] = {}
        for c in contexts:
            check_context(c)
            for rec in (*c.memory, *c.recent):
                key = (c.episode.episode_id, rec.t)
                if key not in self.tokens and key not in missing:
                    missing[key] = rec.rgb
        if missing:
            feats = self.encode(torch.from_numpy(np.stack(list(missing.values()))))
            self.tokens.update(zip(missing, feats))
        out = []
        for c in contexts:
            eid, oldest_recent = c.episode.episode_id, min(r.t for r in c.recent)
            tokens = []
            for i, rec in enumerate(c.memory):
                key = (eid, rec.t)
                pooled = self.tokens[key] if key in self.pooled else self.pool(self.tokens[key])
                if rec.t < oldest_recent and key not in self.pooled:
                    self.tokens[key] = pooled
                    self.pooled.add(key)
                mask = None if c.memory_token_mask is None else c.memory_token_mask[i]
                tokens.append(pooled[self.memory_keep(mask).to(pooled.device)])
            for rec in c.recent:
                if (eid, rec.t) in self.pooled:
                    raise ValueError(f"policy 'vlm': episode {eid}: frame t={rec.t} came back into the recent window")
                tokens.append(self.tokens[(eid, rec.t)])
            out.append(tokens)
        return out

    def clear(self) -> None:
        self.tokens.clear()
        self.pooled.clear()
        self.last_t.clear()

    def forget(self, episode_id: str, held: frozenset[int]) -> None:
        """Drop the cached tokens of the episode's frames outside ``held``."""
        for key in [k for k in self.tokens if k[0] == episode_id and k[1] not in held]:
            del self.tokens[key]
            self.pooled.discard(key)

    def nbytes(self, episode_id: str) -> int:
        """Bytes of the episode's cached tokens."""
        return sum(t.numel() * t.element_size() for k, t in list(self.tokens.items()) if k[0] == episode_id)

    def end_episode(self, episode_id: str) -> None:
        for key in [k for k in self.tokens if k[0] == episode_id]:
            del self.tokens[key]
            self.pooled.discard(key)
        self.last_t.pop(episode_id, None)
