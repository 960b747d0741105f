"""The stream-packed ``vlm`` (``policy.packing=true``): one sequence per episode supervises all of
its decisions (``vlm/packing.py``), the memory selection is the attention mask, and acting computes
each frame's keys once and keeps them (``vlm/stream.py``). Model, tokenizer, vision and saving are
``VLMPolicy``'s; this sibling trains, scores and acts on the stream.

``history_dropout`` (training only) hides a decision's executed actions at that probability.
``instruction_contrast`` (training only) adds a counterfactual-instruction term: each episode of a
batch is also run with another episode's instruction, and every decision's expert answer is pushed
to be likelier with its own (``-log sigmoid(log p_own - log p_swapped)``). Masked memory tokens are
left out of the keys a decision reads.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from decovln.core.actions import ActionChunk, parse_actions
from decovln.core.input_edits import swap_sample_instructions
from decovln.core.interfaces import RECENT_FRAMES, PolicyContext
from decovln.core.types import EpisodeSequence
from decovln.plugins.policies.vlm.packing import (
    ATTENTION,
    Group,
    Plan,
    PlanBuilder,
    StreamLayout,
    history_start,
    register_attention,
)
from decovln.plugins.policies.vlm.policy import VLMPolicy
from decovln.plugins.policies.vlm.stream import PackedStreams
from decovln.plugins.policies.vlm.vision import pool_tokens, pooled_grid


class PackedVLMPolicy(VLMPolicy):
    """``VLMPolicy``'s options with ``packing=True`` (the instruction must come first: frames attend
    to it), plus its training options ``history_dropout`` and ``instruction_contrast``."""

    trains_on = "sequences"

    def __init__(self, corpus: Sequence[str] | None = None, *, packing: bool = True, instruction_position: str = "before",
                 history_dropout: float = 0.0, instruction_contrast: float = 0.0, **options: Any) -> None:
        if not packing:
            raise ValueError("policy 'vlm': PackedVLMPolicy is the stream-packed policy; packing=false is VLMPolicy's "
                             "per-decision prompt")
        if instruction_position != "before":
            raise ValueError(f"policy 'vlm': packing=true puts the instruction first (frames attend to it); "
                             f"instruction_position={instruction_position!r} needs packing=false")
        super().__init__(corpus, packing=True, instruction_position=instruction_position,
                         history_dropout=history_dropout, instruction_contrast=instruction_contrast, **options)
        self.history_dropout = float(history_dropout)  # training only: not saved with the weights
        self.instruction_contrast = float(instruction_contrast)  # training only, as history_dropout
        register_attention()
        self._model.model.language_model.config._attn_implementation = ATTENTION
        pooled = self.prefix + pooled_grid(self.grid, self.pool) ** 2 if self.pool > 1 else 0
        width = max(len(self.prompt.action(a)) for a in range(4))
        self.layout = StreamLayout(self.frame_tokens, pooled, width)
        self.packed_tail = self.prompt.packed_tail
        self._action_ids = {a: self.prompt.action(a) for a in range(4)}
        self._keep_all: np.ndarray | None = None
        self.streams = PackedStreams(self)

    @property
    def min_batch_size(self) -> int:
        """Two with ``instruction_contrast``: the swap takes another episode's instruction."""
        return 2 if self.instruction_contrast else 1

    # ------------------------------------------------------------------ the stream (vlm/stream.py's PackedPolicy)
    def packed_prefix(self, instruction: str) -> list[int]:
        return self.prompt.packed_prefix(instruction)

    def action_ids(self, action: int) -> list[int]:
        return self._action_ids[int(action)]

    def memory_keep_mask(self, mask_row: np.ndarray | None) -> np.ndarray:
        """A memory frame's keep mask over the tokens memory reads (pooled, or full at pool 1)."""
        if mask_row is None:  # every token: one array shared by every frame (callers only read it)
            if self._keep_all is None:
                self._keep_all = self._memory_keep(None).numpy()
            return self._keep_all
        return self._memory_keep(mask_row).numpy()

    def packed_visual(self, frames: torch.Tensor, features: bool = False) -> torch.Tensor:
        """uint8 frames (or cached vision features) ``[N, ...]`` -> each frame's stream tokens (full,
        then pooled), concatenated ``[N * (F + P), D]``."""
        if features:
            projector = self._model.model.multi_modal_projector
            full = projector(frames.to(next(projector.parameters()).dtype))
        else:
            full = self._features(frames)
        if self.layout.pooled:
            full = torch.cat([full, pool_tokens(full, self.pool, self.prefix)], dim=1)
        return full.reshape(-1, full.shape[-1])

    def packed_hidden(self, ids: torch.Tensor, visual: torch.Tensor | None, positions: torch.Tensor, plan: Plan) -> torch.Tensor:
        """The language model's last hidden states ``[L, D]`` of one packed row."""
        embeds = self._model.get_input_embeddings()(ids[None]) if visual is None else self._inputs(ids[None], visual)
        out = self._model.model.language_model(inputs_embeds=embeds, position_ids=positions[None],
                                               attention_mask={"full_attention": plan}, use_cache=False)
        return out.last_hidden_state[0]

    @torch.no_grad()
    def answer_logits(self, contexts: Sequence[PolicyContext]) -> torch.Tensor:
        """Packed inference: the logits of each context's first answer token ``[B, vocab]``, with the
        streams' keys and values (as ``act`` computes them)."""
        self._inference_mode()
        return self.streams.first_logits(contexts)

    # ------------------------------------------------------------------ acting
    def reset(self, batch_size: int) -> None:
        super().reset(batch_size)
        self.streams.clear()

    def end_episode(self, episode_id: str) -> None:
        super().end_episode(episode_id)
        self.streams.end_episode(episode_id)

    def episode_nbytes(self, episode_id: str) -> int:
        """The episode's cached visual tokens and its stream's keys and values."""
        return super().episode_nbytes(episode_id) + self.streams.nbytes(episode_id)

    @torch.no_grad()
    def prepare(self, contexts: Sequence[PolicyContext]) -> None:
        """Store the new frames' keys and values and the executed actions' now."""
        if not contexts:
            return
        self._inference_mode()
        self.streams.prepare(contexts)

    @torch.no_grad()
    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        if not contexts:
            return []
        self._inference_mode()
        return [parse_actions(self.prompt.decode(a), self.prompt.vocabulary) for a in self.streams.answers(contexts)]

    # ------------------------------------------------------------------ training
    def collate(self, samples: Sequence[EpisodeSequence]) -> dict[str, torch.Tensor]:
        """One packed row of every sequence and, with ``instruction_contrast``, the row of the same
        sequences with each other's instructions (keys ``swap_*``; none when the batch holds one
        episode only)."""
        out = self._packed_row(samples)
        if self.instruction_contrast:
            swapped = swap_sample_instructions(samples)
            if any(a.instruction != s.instruction for a, s in zip(swapped, samples)):
                out.update({f"swap_{k}": v for k, v in self._packed_row(swapped).items()})
        return out

    def loss_terms(self, batch: dict[str, torch.Tensor]) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """Weighted cross-entropy of the labelled tokens (in eval mode the answers only) as (sum,
        weight), and the fraction of decisions whose answer is predicted exactly; in training with
        ``instruction_contrast``, its term: that weight times the sum over the decisions of
        ``-log sigmoid(log p_own - log p_swapped)`` over their count (zero when the batch has no
        swapped row)."""
        contrast = self._model.training and self.instruction_contrast and "swap_packed_ids" in batch
        # with a swapped row, the own row's random draws are undone, so both rows drop the same history
        with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else [], enabled=bool(contrast)):
            logits = self._packed_logits(batch)
        labels, decision = batch["labels"], batch["label_decision"]
        weights = batch["loss_weights"] * ((decision >= 0) | self._model.training)
        terms = [((F.cross_entropy(logits, labels, reduction="none") * weights).sum(), weights.sum())]
        if contrast:
            swap = {k.removeprefix("swap_"): v for k, v in batch.items() if k.startswith("swap_")}
            own = self._decision_logp(logits, labels, decision)
            swapped = self._decision_logp(self._packed_logits(swap), swap["labels"], swap["label_decision"])
            margins = F.softplus(swapped - own)
            terms.append((self.instruction_contrast * margins.sum(), torch.tensor(float(len(margins)), device=logits.device)))
        elif self._model.training and self.instruction_contrast:  # every rank's terms are the same list
            terms.append((logits.new_zeros(()), logits.new_zeros(())))
        return terms, self._exact_answers(logits, labels, decision).float().mean()

    def _packed_row(self, samples: Sequence[EpisodeSequence]) -> dict[str, torch.Tensor]:
        """One packed row of every sequence (``vlm/packing.py``): tokens, stream positions, the
        plan's groups, and the labelled positions (answers; in training also the instruction)."""
        if not all(isinstance(s, EpisodeSequence) for s in samples):
            raise ValueError("policy 'vlm': packing=true trains on EpisodeSequence samples (SequenceSamples); "
                             f"got {type(samples[0]).__name__}")
        cached = {s.features is not None for s in samples}
        if len(cached) > 1:
            raise ValueError("policy 'vlm': a batch mixes sequences with cached frame features and sequences with frames")
        layout, history, aux = self.layout, self.options["history"], self.options["instruction_loss"]
        b, ids, pos, frames = PlanBuilder(), [], [], []
        label_pos, labels, weights, decision = [], [], [], []

        def add(tokens: Sequence[int], start: int) -> np.ndarray:
            ids.extend(tokens)
            pos.extend(range(start, start + len(tokens)))
            return b.new(len(tokens))

        # tokens are allocated kind by kind (prefixes, frames, actions, answers): the row is then in
        # the plan's group order and the attention reads each group's queries as a view
        prefixes = [self.packed_prefix(s.instruction) for s in samples]
        lasts = [max((d.t for d in s.decisions), default=-1) + 1 for s in samples]
        prefix_rows = []
        for s, prefix_ids, last in zip(samples, prefixes, lasts):
            if not last:
                raise ValueError(f"policy 'vlm': sequence {s.episode_id} has no decisions")
            prefix_rows.append(add(prefix_ids, 0))
            b.block("prefix", prefix_rows[-1])
        frame_rows = []
        for s, prefix_ids, prefix, last in zip(samples, prefixes, prefix_rows, lasts):
            rows = [add([self.prompt.image_id] * (layout.full + layout.pooled), layout.frame_start(len(prefix_ids), t))
                    for t in range(last)]
            for r in rows:
                b.block("frame", r, [prefix])
            frame_rows.append(rows)
            frames.append((s.features if s.features is not None else s.rgb)[:last])
        action_rows = []
        for s, prefix_ids, prefix, last in zip(samples, prefixes, prefix_rows, lasts):
            acts = [add(self._action_ids[int(a)], layout.action_start(len(prefix_ids), t)) for t, a in enumerate(s.history[: last - 1])]
            if acts:
                b.block("action", np.concatenate(acts), [prefix])
            action_rows.append(acts)
        n_decisions = 0
        for s, prefix_ids, prefix, rows, acts in zip(samples, prefixes, prefix_rows, frame_rows, action_rows):
            if aux:
                start, end = self.prompt.instruction_span(s.instruction, len(prefix_ids))
                label_pos += list(prefix[start - 1: end - 1])
                labels += prefix_ids[start: end]
                weights += [aux] * (end - start)
                decision += [-1] * (end - start)
            for d in s.decisions:
                if d.token_mask is not None and len(d.token_mask) != len(d.memory):
                    raise ValueError(f"policy 'vlm': sequence {s.episode_id} t={d.t}: token mask rows != memory frames")
                if not d.target and d.answer is None:
                    raise ValueError(f"policy 'vlm': sequence {s.episode_id} t={d.t} has neither a target nor an answer")
                answer = self.prompt.answer(d.target) if d.answer is None else self.prompt.text_answer(d.answer)
                if d.answer is None and d.target_weights is not None:
                    answer_weights = self.prompt.answer_weights(d.target, d.target_weights)
                else:
                    answer_weights = [1.0] * len(answer)
                if d.answer is None:  # after a whole chunk or a STOP the answer trie forces the end token
                    answer, answer_weights = answer[:-1], answer_weights[:-1]
                keys = [prefix]
                keys += [layout.memory_part(rows[m], self.memory_keep_mask(None if d.token_mask is None else d.token_mask[i]))
                         for i, m in enumerate(d.memory)]
                keys += [rows[j][: layout.full] for j in range(max(0, d.t - RECENT_FRAMES + 1), d.t + 1)]
                seen = acts[history_start(d.t, history): d.t]
                block = add(self.packed_tail + answer[:-1], layout.action_start(len(prefix_ids), d.t))
                b.block("answer", block, keys + seen, droppable=sum(len(a) for a in seen))
                label_pos += list(block[len(self.packed_tail) - 1:])
                labels += answer
                weights += answer_weights
                decision += [n_decisions] * len(answer)
                n_decisions += 1
        plan = b.build()
        out = {
            "packed_ids": torch.tensor(ids), "packed_positions": torch.tensor(pos),
            ("features" if cached.pop() else "frames"): torch.from_numpy(np.concatenate(frames)),
            "label_positions": torch.tensor(label_pos), "labels": torch.tensor(labels),
            "loss_weights": torch.tensor(weights, dtype=torch.float32), "label_decision": torch.tensor(decision),
            "batch_size": torch.tensor(len(samples)),
        }
        for i, g in enumerate(plan.groups):
            out.update({f"group{i}_q": g.q, f"group{i}_k": g.k, f"group{i}_mask": g.mask, f"group{i}_start": torch.tensor(g.start)})
            if g.droppable is not None:
                out[f"group{i}_droppable"] = g.droppable
        if plan.inverse is not None:
            out["inverse"] = plan.inverse
        return out

    def _packed_logits(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Logits at every labelled position of a packed batch ``[labels, vocab]`` (float32); in
        training each decision is denied its executed actions at probability ``history_dropout``."""
        groups = []
        while f"group{len(groups)}_q" in batch:
            i = len(groups)
            group = Group(batch[f"group{i}_q"], batch[f"group{i}_k"], batch[f"group{i}_mask"], int(batch[f"group{i}_start"]),
                          batch.get(f"group{i}_droppable"))
            groups.append(group.drop(self.history_dropout) if self._model.training else group)
        cached = "features" in batch
        visual = self.packed_visual(batch["features" if cached else "frames"], features=cached)
        plan = Plan(groups, inverse=batch.get("inverse"))
        hidden = self.packed_hidden(batch["packed_ids"], visual, batch["packed_positions"], plan)
        return self._model.lm_head(hidden[batch["label_positions"]]).float()

    @staticmethod
    def _decision_logp(logits: torch.Tensor, labels: torch.Tensor, decision: torch.Tensor) -> torch.Tensor:
        """Per decision of a packed batch: the log-likelihood of its answer's labelled tokens."""
        answer = decision >= 0
        token_logp = -F.cross_entropy(logits[answer], labels[answer], reduction="none")
        return torch.zeros(int(decision.max()) + 1, device=logits.device).index_add(0, decision[answer], token_logp)

    @staticmethod
    def _exact_answers(logits: torch.Tensor, labels: torch.Tensor, decision: torch.Tensor) -> torch.Tensor:
        """Per decision of a packed batch: whether every token of its answer is the argmax."""
        answer = decision >= 0
        wrong = torch.zeros(int(decision.max()) + 1, device=logits.device)
        return wrong.index_add(0, decision[answer], (logits[answer].argmax(-1) != labels[answer]).float()) == 0

    @torch.no_grad()
    def decision_scores(self, samples: Sequence[EpisodeSequence]) -> tuple[np.ndarray, np.ndarray]:
        """Per supervised decision of ``samples`` (stream-packed, in order): whether the answer is
        predicted exactly, and the log-likelihood of its labelled tokens (an action chunk's forced end
        token is not labelled; a text answer's is). Leaves the model in eval mode."""
        self._model.eval()
        batch = {k: v.to(self.device) for k, v in self._packed_row(samples).items()}  # no swapped row: scored as given
        logits, labels, decision = self._packed_logits(batch), batch["labels"], batch["label_decision"]
        logp = self._decision_logp(logits, labels, decision)
        return self._exact_answers(logits, labels, decision).cpu().numpy(), logp.cpu().numpy()


VLMPolicy.packed_sibling = PackedVLMPolicy  # what policy=vlm builds with packing: true (VLMPolicy.variant_for)
