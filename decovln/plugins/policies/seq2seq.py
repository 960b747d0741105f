"""``seq2seq``: a VLN-CE-style recurrent reference policy (the paper's Seq2Seq / CMA rows).

Per step it reads the current frame as the pipeline encoder's RGB embedding and a grid of log mean
depth, and the previous action; a GRU carries the episode's state, which attends over a
bidirectional-GRU encoding of the instruction (cross-modal attention, as VLN-CE's CMA), and a
second GRU over [state, instruction context, frame] predicts one action. No memory strategy: the
recurrence is the memory. Trained on whole demo episodes with teacher forcing
(``trains_on = "episodes"``), the loss on the expert's own labels only; acting keeps one hidden
state per running episode, advanced over every frame it has not read yet.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from decovln.core.actions import Action, ActionChunk
from decovln.core.atomic import atomic_write_json
from decovln.core.depth import cell_log_depth
from decovln.core.interfaces import POLICIES, PolicyContext, TrainablePolicy
from decovln.core.types import FrameRecord, TrainingSample

OPTIONS_FILE = "decovln_policy.json"
DEPTH_SOURCES = ("sensor", "estimate")  # the depth camera, or the encoder's estimate from RGB (RGB-only)
WEIGHTS_FILE = "model.safetensors"
NUM_ACTIONS = len(Action)
START = NUM_ACTIONS  # the "previous action" of an episode's first step


class Seq2SeqNet(nn.Module):
    """Frames ``[B, T, frame_dim + depth_dim]``, previous actions ``[B, T]`` and instruction tokens
    ``[B, L]`` -> action logits ``[B, T, 4]`` and the two GRUs' last hidden states."""

    def __init__(self, vocab: int, frame_dim: int, depth_dim: int, hidden: int, word_dim: int,
                 text_hidden: int, dropout: float) -> None:
        super().__init__()
        self.frame_dim, self.depth_dim = frame_dim, depth_dim
        self.words = nn.Embedding(vocab, word_dim, padding_idx=0)
        self.text = nn.GRU(word_dim, text_hidden, batch_first=True, bidirectional=True)
        visual = hidden // 2 if depth_dim else hidden
        self.rgb = nn.Sequential(nn.Linear(frame_dim, visual), nn.ReLU())
        self.depth = nn.Sequential(nn.Linear(depth_dim, hidden - visual), nn.ReLU()) if depth_dim else None
        self.prev = nn.Embedding(NUM_ACTIONS + 1, 32)
        self.state = nn.GRU(hidden + 32, hidden, batch_first=True)
        self.query = nn.Linear(hidden, 2 * text_hidden)
        self.decide = nn.GRU(2 * hidden + 2 * text_hidden, hidden, batch_first=True)
        self.drop = nn.Dropout(dropout)
        self.head = nn.Linear(hidden, NUM_ACTIONS)

    def encode_text(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``[B, L, 2 * text_hidden]``; each instruction is read over its own tokens only (packed),
        so padding never enters its encoding (zeros at the padded places)."""
        packed = nn.utils.rnn.pack_padded_sequence(self.words(tokens), mask.sum(1).cpu(), batch_first=True,
                                                   enforce_sorted=False)
        return nn.utils.rnn.pad_packed_sequence(self.text(packed)[0], batch_first=True, total_length=tokens.shape[1])[0]

    def forward(self, frames: torch.Tensor, prev: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor,
                hidden: tuple[torch.Tensor, torch.Tensor] | None = None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        visual = self.rgb(frames[..., : self.frame_dim])
        if self.depth is not None:
            visual = torch.cat([visual, self.depth(frames[..., self.frame_dim:])], -1)
        visual = self.drop(visual)
        h_state, h_decide = hidden if hidden is not None else (None, None)
        state, h_state = self.state(torch.cat([visual, self.prev(prev)], -1), h_state)
        scores = torch.einsum("btd,bld->btl", self.query(state), text) / text.shape[-1] ** 0.5
        attended = scores.masked_fill(~text_mask[:, None, :], float("-inf")).softmax(-1) @ text
        out, h_decide = self.decide(self.drop(torch.cat([state, attended, visual], -1)), h_decide)
        return self.head(self.drop(out)), (h_state, h_decide)


def _estimate(record: FrameRecord) -> np.ndarray | None:
    """The encoder's depth estimate of a frame; a frame with an embedding but no estimate is an error
    (a blanked frame has neither)."""
    if record.depth_estimate is None and record.embedding is not None:
        raise ValueError("policy 'seq2seq': depth_source=estimate, but the frames carry no depth estimate: the "
                         "encoder estimates none (tiny_clip does with depth_weight > 0); use depth_source=sensor")
    return record.depth_estimate


@dataclass
class _Running:
    """What acting keeps per episode: the encoded instruction, the GRU states, the next frame to read."""

    text: torch.Tensor
    mask: torch.Tensor
    hidden: tuple[torch.Tensor, torch.Tensor] | None
    next_t: int = 0
    logits: torch.Tensor | None = None


@POLICIES.register("seq2seq")
class Seq2SeqPolicy(TrainablePolicy):
    """Options: ``depth_grid`` (a ``g x g`` grid of log mean depth per frame; 0 = none),
    ``depth_source`` (``sensor``: the depth camera; ``estimate``: the encoder's estimate from RGB, so
    the policy is RGB-only),
    ``frame_dim`` (the encoder's embedding size), ``hidden``, ``word_dim``, ``text_hidden``,
    ``dropout``, ``max_instruction_tokens``, ``tokenizer_vocab_size``, ``seed``, ``device``."""

    trains_on: ClassVar[str] = "episodes"
    sees_every_frame: ClassVar[bool] = True

    def __init__(
        self,
        corpus: Sequence[str] | None = None,
        frame_dim: int = 128,
        depth_grid: int = 4,
        depth_source: str = "sensor",
        hidden: int = 256,
        word_dim: int = 64,
        text_hidden: int = 128,
        dropout: float = 0.1,
        max_instruction_tokens: int = 80,
        tokenizer_vocab_size: int = 1000,
        seed: int = 0,
        device: str = "auto",
        tokenizer: Any = None,
    ) -> None:
        if depth_grid < 0:
            raise ValueError(f"policy 'seq2seq': depth_grid={depth_grid} must be >= 0 (0: RGB only)")
        if depth_source not in DEPTH_SOURCES:
            raise ValueError(f"policy 'seq2seq': depth_source={depth_source!r}; valid: {', '.join(DEPTH_SOURCES)}")
        if tokenizer is None:
            if corpus is None:
                raise ValueError("policy 'seq2seq': give `corpus` (instruction texts to train the tokenizer on) "
                                 "for a new model, or load a saved one with Seq2SeqPolicy.load(dir)")
            from decovln.core.tokenizers import train_tokenizer

            tokenizer = train_tokenizer(corpus, tokenizer_vocab_size, lowercase=True)
        self.tokenizer = tokenizer
        self.options: dict[str, Any] = {
            "frame_dim": frame_dim, "depth_grid": depth_grid, "depth_source": depth_source, "hidden": hidden, "word_dim": word_dim,
            "text_hidden": text_hidden, "dropout": dropout, "max_instruction_tokens": max_instruction_tokens,
        }
        torch.manual_seed(seed)
        net = Seq2SeqNet(len(tokenizer), frame_dim, depth_grid**2, hidden, word_dim, text_hidden, dropout)
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self._model = net.to(device).eval()
        self._running: dict[str, _Running] = {}

    # ------------------------------------------------------------------ persistence
    @property
    def model(self) -> nn.Module:
        return self._model

    def save(self, directory: str | Path, state_dict: dict[str, torch.Tensor] | None = None) -> None:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        weights = self._model.state_dict() if state_dict is None else state_dict
        save_file({k: v.contiguous() for k, v in weights.items()}, directory / WEIGHTS_FILE)
        self.tokenizer.save_pretrained(directory)
        atomic_write_json(directory / OPTIONS_FILE, self.options)

    @classmethod
    def load(cls, directory: str | Path, **overrides: Any) -> "Seq2SeqPolicy":
        from transformers import PreTrainedTokenizerFast

        directory = Path(directory)
        if not (directory / WEIGHTS_FILE).is_file():
            raise FileNotFoundError(f"policy 'seq2seq': no {WEIGHTS_FILE} in {directory}")
        options = json.loads((directory / OPTIONS_FILE).read_text())
        policy = cls(tokenizer=PreTrainedTokenizerFast.from_pretrained(directory), **{**options, **overrides})
        policy._model.load_state_dict(load_file(directory / WEIGHTS_FILE, device=str(policy.device)))
        return policy

    # ------------------------------------------------------------------ inputs
    def frame_features(self, records: Sequence[FrameRecord]) -> np.ndarray:
        """float32 ``[N, frame_dim + depth_grid**2]``: each frame's encoder embedding (zeros where a
        record has none, as for a blanked frame) and its grid of log1p mean depth (zeros without depth),
        from the depth sensor or from the encoder's estimate (``depth_source``)."""
        dim, grid = self.options["frame_dim"], self.options["depth_grid"]
        estimated = self.options["depth_source"] == "estimate"
        out = np.zeros((len(records), dim + grid * grid), np.float32)
        for i, r in enumerate(records):
            if r.embedding is not None:
                emb = np.asarray(r.embedding, np.float32).reshape(-1)
                if len(emb) != dim:
                    raise ValueError(f"policy 'seq2seq': frame_dim={dim} but the encoder's embeddings have {len(emb)} "
                                     "values; set policy.frame_dim to the encoder's embedding size")
                out[i, :dim] = emb
        if not grid:
            return out
        depths = [_estimate(r) if estimated else r.depth for r in records]
        with_depth = [i for i, d in enumerate(depths) if d is not None]
        if with_depth:
            depth = np.stack([np.asarray(depths[i], np.float32).reshape(*np.shape(depths[i])[:2], 1) for i in with_depth])
            out[with_depth, dim:] = cell_log_depth(depth, 1, grid).reshape(len(with_depth), -1).numpy()
        return out

    def _tokens(self, instructions: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        limit = self.options["max_instruction_tokens"]
        rows = [self.tokenizer(text, add_special_tokens=False)["input_ids"] for text in instructions]
        for r in rows:
            if len(r) > limit:
                warnings.warn(f"policy 'seq2seq': an instruction of {len(r)} tokens was cut to its first {limit} "
                              f"(policy.max_instruction_tokens); {len(r) - limit} cut", stacklevel=2)
        rows = [r[:limit] or [0] for r in rows]
        width = max(len(r) for r in rows)
        ids = torch.tensor([r + [0] * (width - len(r)) for r in rows], dtype=torch.long)
        mask = torch.tensor([[True] * len(r) + [False] * (width - len(r)) for r in rows])
        return ids, mask

    # ------------------------------------------------------------------ acting
    def reset(self, batch_size: int) -> None:
        self._running.clear()

    def end_episode(self, episode_id: str) -> None:
        self._running.pop(episode_id, None)

    def _start(self, contexts: Sequence[PolicyContext]) -> None:
        fresh = [c for c in contexts if c.episode.episode_id not in self._running
                 or c.t < self._running[c.episode.episode_id].next_t - 1]  # unseen, or a new run of the episode
        if not fresh:
            return
        ids, mask = self._tokens([c.episode.instruction.instruction_text for c in fresh])
        text = self._model.encode_text(ids.to(self.device), mask.to(self.device))
        for i, c in enumerate(fresh):
            self._running[c.episode.episode_id] = _Running(text[i: i + 1], mask[i: i + 1].to(self.device), None)

    @torch.no_grad()
    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        """Read every frame up to ``t`` not read yet (from ``context.recent``), one step per GRU call
        batched over the episodes, then take the most likely action of the last step."""
        self._model.eval()
        self._start(contexts)
        runs = [self._running[c.episode.episode_id] for c in contexts]
        for c, run in zip(contexts, runs):
            if run.next_t <= c.t and not any(r.t == run.next_t for r in c.recent):
                raise ValueError(f"policy 'seq2seq': episode {c.episode.episode_id}: frame {run.next_t} is not in "
                                 f"context.recent (t={c.t}); the policy must be asked at least every "
                                 f"{len(c.recent)} steps")
        while True:
            todo = [(c, run) for c, run in zip(contexts, runs) if run.next_t <= c.t]
            if not todo:
                break
            records = [next(r for r in c.recent if r.t == run.next_t) for c, run in todo]
            frames = torch.from_numpy(self.frame_features(records)).to(self.device)[:, None]
            prev = torch.tensor([[int(c.actions[run.next_t - 1]) if 0 < run.next_t <= len(c.actions) else START]
                                 for c, run in todo], device=self.device)
            width = max(run.text.shape[1] for _, run in todo)
            text = torch.cat([F.pad(run.text, (0, 0, 0, width - run.text.shape[1])) for _, run in todo])
            mask = torch.cat([F.pad(run.mask, (0, width - run.mask.shape[1])) for _, run in todo])
            zeros = torch.zeros(1, 1, self.options["hidden"], device=self.device)  # a GRU's own initial state
            hidden = tuple(torch.cat([run.hidden[k] if run.hidden is not None else zeros for _, run in todo], dim=1)
                           for k in range(2))
            logits, (h_state, h_decide) = self._model(frames, prev, text, mask, hidden)
            for i, (_, run) in enumerate(todo):
                run.hidden = (h_state[:, i: i + 1], h_decide[:, i: i + 1])
                run.logits, run.next_t = logits[i, -1], run.next_t + 1
        return [ActionChunk((Action(int(run.logits.argmax())),)) for run in runs]

    # ------------------------------------------------------------------ training
    def collate(self, samples: Sequence[TrainingSample]) -> dict[str, torch.Tensor]:
        """Episode samples (``decovln.pipeline.graph.demos.EpisodeSamples``): cached frame features
        ``[T+1, D]``, one target per step, weights 0 where the expert was not asked."""
        for s in samples:
            if s.recent_features is None or len(s.recent_features) < len(s.target):
                raise ValueError(f"policy 'seq2seq': sample {s.episode_id} is not an episode sample with a frame "
                                 "feature per step (it trains on decovln.pipeline.graph.demos.EpisodeSamples)")
        steps = max(len(s.target) for s in samples)
        dim = self.options["frame_dim"] + self.options["depth_grid"] ** 2
        frames = torch.zeros(len(samples), steps, dim)
        prev = torch.full((len(samples), steps), START, dtype=torch.long)
        target = torch.zeros(len(samples), steps, dtype=torch.long)
        weight = torch.zeros(len(samples), steps)
        for b, s in enumerate(samples):
            n = len(s.target)
            frames[b, :n] = torch.as_tensor(np.asarray(s.recent_features[:n], np.float32))
            history = list(s.history[: n - 1])
            prev[b, 1: 1 + len(history)] = torch.tensor(history, dtype=torch.long)
            target[b, :n] = torch.tensor([int(a) for a in s.target])
            weight[b, :n] = torch.ones(n) if s.target_weights is None else torch.as_tensor(s.target_weights)
        ids, mask = self._tokens([s.instruction for s in samples])
        return {"frames": frames, "prev": prev, "target": target, "weight": weight, "text": ids, "text_mask": mask}

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Weighted cross-entropy over the labelled steps and the share of them predicted exactly."""
        text = self._model.encode_text(batch["text"], batch["text_mask"])
        logits, _ = self._model(batch["frames"], batch["prev"], text, batch["text_mask"])
        weight = batch["weight"]
        loss = F.cross_entropy(logits.flatten(0, 1), batch["target"].flatten(), reduction="none")
        loss = (loss * weight.flatten()).sum() / weight.sum().clamp(min=1e-8)
        labelled = weight > 0
        correct = ((logits.argmax(-1) == batch["target"]) & labelled).sum() / labelled.sum().clamp(min=1)
        return loss, correct.float()

    def parameter_groups(self, lr_lm: float, lr_vision: float | None) -> list[dict[str, Any]]:
        """One group at ``lr_lm``: the frame features come from the frozen pipeline encoder."""
        return [{"name": "seq2seq", "params": list(self._model.parameters()), "lr": lr_lm}]
