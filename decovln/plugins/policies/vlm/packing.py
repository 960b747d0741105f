"""Stream packing of the ``vlm`` policy: one sequence per episode, the attention mask as the loop.

An episode is one stream of tokens whose positions depend only on the step ``t``::

    prefix       head + instruction + task text               positions 0 .. I-1
    frame t      F full tokens, then P pooled (memory) tokens  s_t .. s_t+F+P-1,  s_t = I + t (F+P+A)
    action t     the executed action's A tokens               s_t+F+P ..
    answer at t  tail + answer tokens (a branch nobody reads)  s_t+F+P ..

and each block of queries attends to exactly what the rollout gives the policy:

    prefix       -> prefix (causal)
    frame t      -> prefix, frame t (causal)
    actions      -> prefix, earlier actions (causal)
    answer at t  -> prefix, the pooled tokens of the frames the memory selects at t (its token mask
                    applied), the full tokens of frames t-3..t, the last ``history`` actions before
                    t (which training may hide: ``policy.history_dropout``), its own block (causal)

A frame's keys and values therefore never depend on the decision that reads them: training runs
all of an episode's decisions in one forward pass, and inference computes each frame's keys once
and keeps them (``vlm/stream.py``). The attention runs block-sparse: ``Plan`` lists query blocks
and the keys each reads, grouped by kind and padded within a group, and ``packed_attention`` (a
transformers attention function) gathers them; keys may also come from ``Plan.external``, keys and
values stored by earlier calls.
"""

from __future__ import annotations

import functools
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

ATTENTION = "decovln_packed"
HALF = (torch.bfloat16, torch.float16)
KV = torch.Tensor
"""Keys and values of some tokens at every layer: ``[layers, 2, kv_heads, tokens, head_dim]``."""


@dataclass
class Group:
    """Query blocks of one kind, padded: ``q`` ``[G, Q]`` row positions (-1: padding), ``k``
    ``[G, K]`` key indices into ``[external ; row]``, ``mask`` ``[G, Q, K]``; ``start`` >= 0 when
    the queries are the row's positions ``start .. start + G*Q - 1`` in order (read as a view)."""

    q: torch.Tensor
    k: torch.Tensor
    mask: torch.Tensor
    start: int = -1
    droppable: torch.Tensor | None = None  # [G, K]: the keys training may hide from a block (history dropout)

    def drop(self, p: float) -> "Group":
        """The group with each block's droppable keys hidden at probability ``p`` (one draw per block,
        from torch's global generator, which the trainer seeds)."""
        if self.droppable is None or p <= 0:
            return self
        hidden = self.droppable & (torch.rand(len(self.q), device=self.q.device) < p)[:, None]
        return Group(self.q, self.k, self.mask & ~hidden[:, None, :], self.start)


@dataclass
class Plan:
    """What every query of a row attends to. ``external``: stored keys and values ``KV`` the row's
    keys index first; ``capture``: keep each layer's keys and values of the row (``captured``)."""

    groups: list[Group]
    external: KV | None = None
    inverse: torch.Tensor | None = None  # row position -> index into the groups' outputs (None: in order)
    capture: bool = False
    captured: dict[int, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)

    def captured_kv(self) -> KV:
        """The row's keys and values, ``KV`` ``[layers, 2, kv_heads, L, head_dim]``."""
        return torch.stack([torch.stack(self.captured[i]) for i in range(len(self.captured))])


def packed_attention(module: torch.nn.Module, query: torch.Tensor, key: torch.Tensor, value: torch.Tensor,
                     attention_mask, dropout: float = 0.0, scaling: float | None = None, **kwargs):
    """A transformers attention function: a ``Plan`` as attention mask runs the row block-sparse;
    anything else goes to PyTorch's SDPA (the vision tower, plain prompts)."""
    if not isinstance(attention_mask, Plan):
        from transformers.integrations.sdpa_attention import sdpa_attention_forward

        return sdpa_attention_forward(module, query, key, value, attention_mask, dropout=dropout, scaling=scaling, **kwargs)
    plan = attention_mask
    if query.shape[0] != 1:
        raise ValueError(f"packed attention: one packed row per call, got a batch of {query.shape[0]}")
    q, k, v = query[0], key[0], value[0]  # [heads, L, d], [kv_heads, L, d]
    if plan.capture:
        plan.captured[module.layer_idx] = (k, v)
    if plan.external is not None:
        ek, ev = plan.external[module.layer_idx]
        k, v = torch.cat([ek.to(k.dtype), k], dim=1), torch.cat([ev.to(v.dtype), v], dim=1)
    if q.device.type == "cpu" and (torch.is_autocast_enabled("cpu") or q.dtype in HALF):
        # CPU SDPA's 16-bit backward runs ~2.5x slower than float32's on these small blocks (benchmarks/
        # bench_sft.py's profile): under autocast (where Qwen2's rotary embedding leaves
        # q and k in float32 but SDPA would cast them down) or in a 16-bit model, blocks attend in float32
        with torch.autocast("cpu", enabled=False):
            out = _attend(plan, q.float(), k.float(), v.float(), scaling)
        return (out.to(q.dtype) if q.dtype in HALF else out)[None], None  # autocast's next linear casts it
    return _attend(plan, q, k, v, scaling)[None], None


def _attend(plan: Plan, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, scaling: float | None) -> torch.Tensor:
    """The row's attention output ``[L, heads, d]``, block by block as ``plan`` groups them."""
    heads, _, dim = q.shape
    outs = []
    for g in plan.groups:
        n, width = g.q.shape
        if g.start >= 0:
            gq = q[:, g.start: g.start + n * width].reshape(heads, n, width, dim).transpose(0, 1)
        else:
            gq = _rows(q, g.q.clamp(min=0))
        o = F.scaled_dot_product_attention(gq, _rows(k, g.k), _rows(v, g.k), attn_mask=g.mask[:, None],
                                           scale=scaling, enable_gqa=heads != k.shape[0])
        o = o.transpose(1, 2)  # [G, Q, heads, d]
        outs.append(o.reshape(n * width, heads, dim) if g.start >= 0 else o[g.q >= 0])
    out = torch.cat(outs)
    return out if plan.inverse is None else out[plan.inverse]


def _rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[:, index]`` as ``[G, heads, Q, d]`` by ``index_select``, whose backward (``index_add``)
    sums in a fixed order on CPU: advanced indexing's scatter-add does not, and SFT would not repeat.
    The tokens are gathered as rows of all heads (``[L, heads * d]``): the same sums in the same
    order as gathering per head, in half the time."""
    heads, length, dim = x.shape
    rows = x.transpose(0, 1).reshape(length, heads * dim).index_select(0, index.flatten())
    return rows.view(*index.shape, heads, dim).permute(0, 2, 1, 3)


@functools.lru_cache(maxsize=256)
def _causal(n: int) -> np.ndarray:
    """The ``[n, n]`` lower triangle of a block's own queries (read-only: shared by every block)."""
    out = np.tril(np.ones((n, n), bool))
    out.flags.writeable = False
    return out


def history_start(t: int, history: int) -> int:
    """The first executed action the answer at step ``t`` reads (the last ``history``; 0: none)."""
    return max(0, t - history) if history else t


def register_attention() -> None:
    """Make ``ATTENTION`` a transformers attention implementation (its causal masks are SDPA's)."""
    from transformers import AttentionInterface
    from transformers.masking_utils import AttentionMaskInterface, sdpa_mask

    AttentionInterface.register(ATTENTION, packed_attention)
    AttentionMaskInterface.register(ATTENTION, sdpa_mask)


class PlanBuilder:
    """Collects a row's tokens and its query blocks; ``build`` pads them into a ``Plan``.

    Key references are numpy index arrays: row positions ``>= 0``, or ``external(kv)`` handles
    (negative, resolved to the front of the key space)."""

    def __init__(self) -> None:
        self.length = 0
        self._external: list[KV] = []
        self._external_length = 0
        self._blocks: dict[str, list[tuple[np.ndarray, np.ndarray, int]]] = defaultdict(list)

    def new(self, count: int) -> np.ndarray:
        """Row positions for ``count`` new tokens."""
        out = np.arange(self.length, self.length + count)
        self.length += count
        return out

    def external(self, kv: KV) -> np.ndarray:
        """Key references to stored keys and values (``KV`` of ``n`` tokens)."""
        start = self._external_length
        self._external.append(kv)
        self._external_length += kv.shape[3]
        return -1 - np.arange(start, self._external_length)

    def block(self, kind: str, queries: np.ndarray, keys: Sequence[np.ndarray] = (), droppable: int = 0) -> np.ndarray:
        """Queries (row positions) that attend to ``keys`` and causally to themselves; returns the
        block's full key references (``keys`` then the queries). The last ``droppable`` of ``keys``
        are those training may hide from the block (``Group.drop``)."""
        refs = np.concatenate([*keys, queries]).astype(np.int64) if len(keys) else np.asarray(queries, np.int64)
        if not 0 <= droppable <= len(refs) - len(queries):
            raise ValueError(f"packed plan: {droppable} droppable keys of a block with {len(refs) - len(queries)} keys")
        self._blocks[kind].append((np.asarray(queries, np.int64), refs, droppable))
        return refs

    def resolve(self, refs: np.ndarray) -> np.ndarray:
        """Key references as indices into ``[external ; row]`` (what ``Group.k`` holds)."""
        return np.where(refs < 0, -1 - refs, refs + self._external_length)

    def build(self, capture: bool = False, device: torch.device | str = "cpu") -> Plan:
        groups, order = [], []
        for blocks in self._blocks.values():
            n, width_q, width_k = len(blocks), max(len(q) for q, _, _ in blocks), max(len(k) for _, k, _ in blocks)
            q = np.full((n, width_q), -1, np.int64)
            k = np.zeros((n, width_k), np.int64)
            mask = np.zeros((n, width_q, width_k), bool)
            droppable = np.zeros((n, width_k), bool)
            for i, (queries, refs, drops) in enumerate(blocks):
                own = len(refs) - len(queries)
                q[i, : len(queries)] = queries
                k[i, : len(refs)] = self.resolve(refs)
                mask[i, : len(queries), :own] = True
                droppable[i, own - drops: own] = True
                mask[i, : len(queries), own: len(refs)] = _causal(len(queries))
                mask[i, len(queries):, 0] = True  # padding rows read one key (no all-masked row), then are dropped
            valid = q[q >= 0]
            order.append(valid)
            start = int(q[0, 0]) if valid.size == q.size and np.array_equal(valid, np.arange(q[0, 0], q[0, 0] + q.size)) else -1
            groups.append(Group(torch.from_numpy(q).to(device), torch.from_numpy(k).to(device), torch.from_numpy(mask).to(device), start,
                                torch.from_numpy(droppable).to(device) if droppable.any() else None))
        order = np.concatenate(order) if order else np.zeros(0, np.int64)
        if len(order) != self.length or len(np.unique(order)) != self.length:
            raise ValueError(f"packed plan: {self.length} tokens but {len(order)} queries ({len(np.unique(order))} distinct); "
                             "every token must be the query of exactly one block")
        inverse = None if np.array_equal(order, np.arange(self.length)) else torch.from_numpy(np.argsort(order)).to(device)
        external = torch.cat(self._external, dim=3) if self._external else None
        return Plan(groups, external, inverse, capture)


@dataclass(frozen=True)
class StreamLayout:
    """Token counts and positions of the packed stream: ``prefix`` ids of an instruction come from
    the prompt; ``full``/``pooled`` tokens per frame (``pooled`` 0: memory reads the full tokens);
    ``action_width``: the stream slots per step for the executed action's tokens."""

    full: int
    pooled: int
    action_width: int

    @property
    def step(self) -> int:
        return self.full + self.pooled + self.action_width

    def frame_start(self, prefix: int, t: int) -> int:
        return prefix + t * self.step

    def action_start(self, prefix: int, t: int) -> int:
        """Where action ``t`` and the answer branch at step ``t`` begin."""
        return self.frame_start(prefix, t) + self.full + self.pooled

    def memory_part(self, frame: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """The key references a memory frame offers: its pooled tokens (else its full ones), kept."""
        part = frame[self.full:] if self.pooled else frame[: self.full]
        return part[keep]
