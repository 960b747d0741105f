"""Inference of the stream-packed ``vlm`` (``policy.packing``): keys and values kept per episode.

Each episode (or serve session) keeps the stream's keys and values (``vlm/packing.py``): the prefix,
each frame's full and pooled tokens, and the executed actions. A decision feeds only what is new —
the frames and actions that arrived since the episode's last decision, and the answer's tail — in
one block-sparse forward pass whose answer block reads the stored keys of its memory selection and
recent window; then the constrained greedy answer is generated over exactly those keys. Frames the
loop no longer holds (``PolicyContext.held_frames``) are dropped, and a frame older than the recent
window keeps its pooled tokens only, so what is stored stays bounded by what the memory may select.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from decovln.core.interfaces import PolicyContext
from decovln.plugins.policies.vlm.frame_cache import check_context
from decovln.plugins.policies.vlm.packing import KV, Plan, PlanBuilder, StreamLayout, history_start


class PackedPolicy(Protocol):
    """What the streams use of a ``PackedVLMPolicy``."""

    layout: StreamLayout
    options: dict[str, Any]
    packed_tail: list[int]
    prompt: Any
    trie: Any
    model: torch.nn.Module
    device: torch.device

    def packed_prefix(self, instruction: str) -> list[int]: ...
    def action_ids(self, action: int) -> list[int]: ...
    def memory_keep_mask(self, mask_row: np.ndarray | None) -> np.ndarray: ...
    def packed_visual(self, frames: torch.Tensor, features: bool = False) -> torch.Tensor: ...
    def packed_hidden(self, ids: torch.Tensor, visual: torch.Tensor | None, positions: torch.Tensor, plan: Plan) -> torch.Tensor: ...


@dataclass
class EpisodeStream:
    """The stored keys and values of one episode's stream."""

    prefix: KV | None = None
    prefix_length: int = 0
    full: dict[int, KV] = field(default_factory=dict)
    pooled: dict[int, KV] = field(default_factory=dict)
    actions: list[KV] = field(default_factory=list)
    last_t: int = -1

    def frames(self) -> set[int]:
        return set(self.full) | set(self.pooled)

    def nbytes(self) -> int:
        tensors = [self.prefix, *self.full.values(), *self.pooled.values(), *self.actions]
        return sum(t.numel() * t.element_size() for t in tensors if t is not None)


@dataclass
class _Pending:
    """Row positions of new tokens whose keys and values go into a stream after the forward pass."""

    stream: EpisodeStream
    kind: str  # prefix | frame | action
    rows: np.ndarray
    t: int = 0


class PackedStreams:
    """Per-episode streams of a ``PackedVLMPolicy`` and its decisions over them."""

    def __init__(self, policy: PackedPolicy) -> None:
        self.policy = policy
        self.streams: dict[str, EpisodeStream] = {}

    def clear(self) -> None:
        self.streams.clear()

    def end_episode(self, episode_id: str) -> None:
        self.streams.pop(episode_id, None)

    def nbytes(self, episode_id: str) -> int:
        stream = self.streams.get(episode_id)
        return 0 if stream is None else stream.nbytes()

    def _stream(self, c: PolicyContext) -> EpisodeStream:
        stream = self.streams.get(c.episode.episode_id)
        if stream is None or c.t < stream.last_t:  # a new run of the episode
            stream = self.streams[c.episode.episode_id] = EpisodeStream()
        stream.last_t = c.t
        return stream

    def _ingest(self, contexts: Sequence[PolicyContext], answer: bool = True) -> tuple[torch.Tensor, list[KV], list[int]] | None:
        """One forward pass over what is new; per context: the logits of its first answer token,
        the keys and values its answer reads (``KV``) and the position of its next answer token.
        ``answer=False``: only store the new tokens' keys and values (no memory, no answer; None)."""
        p, layout = self.policy, self.policy.layout
        b, ids, positions, frames, pending, answers = PlanBuilder(), [], [], [], [], []
        history = p.options["history"]

        def add(tokens: Sequence[int], start: int) -> np.ndarray:
            ids.extend(tokens)
            positions.extend(range(start, start + len(tokens)))
            return b.new(len(tokens))

        for c in contexts:
            check_context(c)
            s = self._stream(c)
            if s.prefix is None:
                prefix_ids = p.packed_prefix(c.episode.instruction.instruction_text)
                s.prefix_length = len(prefix_ids)
                prefix = add(prefix_ids, 0)
                b.block("prefix", prefix)
                pending.append(_Pending(s, "prefix", prefix))
            else:
                prefix = b.external(s.prefix)
            new: dict[int, np.ndarray] = {}
            for rec in (*c.memory, *c.recent):
                if rec.t in s.frames() or rec.t in new:
                    continue
                rows = add([p.prompt.image_id] * (layout.full + layout.pooled), layout.frame_start(s.prefix_length, rec.t))
                b.block("frame", rows, [prefix])
                frames.append(rec.rgb)
                pending.append(_Pending(s, "frame", rows, rec.t))
                new[rec.t] = rows
            done = len(s.actions)
            action_rows = []
            for j, a in enumerate(c.actions[done:], start=done):
                rows = add(p.action_ids(int(a)), layout.action_start(s.prefix_length, j))
                action_rows.append(rows)
                pending.append(_Pending(s, "action", rows, j))
            if action_rows:
                b.block("action", np.concatenate(action_rows), [prefix, *([b.external(torch.cat(s.actions, 3))] if s.actions else [])])
            if not answer:
                continue
            keys = [prefix]
            for i, rec in enumerate(c.memory):
                keep = p.memory_keep_mask(None if c.memory_token_mask is None else c.memory_token_mask[i])
                if rec.t in new:
                    keys.append(layout.memory_part(new[rec.t], keep))
                else:
                    stored = s.pooled[rec.t] if layout.pooled else s.full[rec.t]
                    keys.append(b.external(stored[:, :, :, torch.from_numpy(keep)]))
            for rec in c.recent:
                if rec.t in new:
                    keys.append(new[rec.t][: layout.full])
                elif rec.t in s.full:
                    keys.append(b.external(s.full[rec.t]))
                else:
                    raise ValueError(f"policy 'vlm': episode {c.episode.episode_id}: frame t={rec.t} came back into the recent window")
            for j in range(history_start(c.t, history), min(c.t, len(c.actions))):
                keys.append(action_rows[j - done] if j >= done else b.external(s.actions[j]))
            start = layout.action_start(s.prefix_length, c.t)
            tail = add(p.packed_tail, start)
            answers.append((b.block("answer", tail, keys), tail, start + len(tail)))
        if ids:  # else prepared already: nothing new to store (an answer always adds its tail)
            visual = p.packed_visual(torch.from_numpy(np.stack(frames))) if frames else None
            device = p.device
            plan = b.build(capture=True, device=device)
            hidden = p.packed_hidden(torch.tensor(ids, device=device), visual, torch.tensor(positions, device=device), plan)
            row_kv = plan.captured_kv()
            for item in pending:
                kv = row_kv[:, :, :, torch.from_numpy(item.rows).to(row_kv.device)]
                if item.kind == "prefix":
                    item.stream.prefix = kv
                elif item.kind == "frame":
                    item.stream.full[item.t] = kv[:, :, :, : layout.full]
                    if layout.pooled:
                        item.stream.pooled[item.t] = kv[:, :, :, layout.full:]
                else:
                    item.stream.actions.append(kv)
        for c in contexts:  # the plan holds what the answers read: the streams may drop it now
            self._evict(c)
        if not answer:
            return None
        every = row_kv if plan.external is None else torch.cat([plan.external, row_kv], dim=3)
        reads = [every[:, :, :, torch.from_numpy(b.resolve(refs)).to(every.device)] for refs, _, _ in answers]
        logits = p.model.lm_head(hidden[torch.tensor([int(tail[-1]) for _, tail, _ in answers], device=device)]).float()
        return logits, reads, [nxt for _, _, nxt in answers]

    def _evict(self, c: PolicyContext) -> None:
        s, oldest_recent = self.streams[c.episode.episode_id], min(r.t for r in c.recent)
        for t in list(s.frames()):
            if c.held_frames is not None and t not in c.held_frames:
                s.full.pop(t, None)
                s.pooled.pop(t, None)
            elif t < oldest_recent and self.policy.layout.pooled:
                s.full.pop(t, None)

    @torch.no_grad()
    def prepare(self, contexts: Sequence[PolicyContext]) -> None:
        """Store the keys and values of what arrived since each context's last call (its frames,
        full and pooled, and executed actions), so its next decision computes only its answer."""
        self._ingest(contexts, answer=False)

    @torch.no_grad()
    def first_logits(self, contexts: Sequence[PolicyContext]) -> torch.Tensor:
        """The logits of each context's first answer token ``[B, vocab]`` (the decision's input)."""
        return self._ingest(contexts)[0]

    @torch.no_grad()
    def answers(self, contexts: Sequence[PolicyContext]) -> list[list[int]]:
        """Greedy answers constrained to the answer trie; each token reads its decision's keys."""
        p, trie = self.policy, self.policy.trie
        logits, reads, nxt = self._ingest(contexts)
        logits, device = logits.cpu(), p.device
        nodes, answers, active = [0] * len(contexts), [[] for _ in contexts], set(range(len(contexts)))
        while True:
            queued: dict[int, list[int]] = {}
            for i in sorted(active):
                if trie.is_leaf(nodes[i]):
                    continue
                chain, nodes[i] = trie.choose(nodes[i], logits[i])
                answers[i].extend(chain)
                if not trie.is_leaf(nodes[i]):
                    queued[i] = chain
            if not queued:
                return answers
            b, ids, positions, rows = PlanBuilder(), [], [], {}
            for i, chain in queued.items():
                rows[i] = b.new(len(chain))
                ids.extend(chain)
                positions.extend(range(nxt[i], nxt[i] + len(chain)))
                b.block("answer", rows[i], [b.external(reads[i])])
                nxt[i] += len(chain)
            plan = b.build(capture=True, device=device)
            hidden = p.packed_hidden(torch.tensor(ids, device=device), None, torch.tensor(positions, device=device), plan)
            row_kv = plan.captured_kv()
            active = set(queued)
            logits = torch.zeros(len(contexts), logits.shape[1])
            for i, r in rows.items():
                reads[i] = torch.cat([reads[i], row_kv[:, :, :, torch.from_numpy(r).to(row_kv.device)]], dim=3)
                logits[i] = p.model.lm_head(hidden[int(r[-1])]).float().cpu()
