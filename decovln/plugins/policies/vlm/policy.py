"""The ``vlm`` policy: LLaVA (SigLIP + Qwen2) reading the navigation prompt, writing one chunk.

``VLMPolicy`` holds what both ways of running it share (model, tokenizer, vision, saving) and runs
the paper's per-decision prompt; ``policy=vlm`` with ``packing: true`` builds its sibling
``PackedVLMPolicy`` (``vlm/packed_policy.py``) instead, from the same registry name and options.

Two ways to build it:

* ``VLMPolicy(corpus=texts, **sizes)`` trains a tokenizer on ``texts`` (the instructions) plus the
  prompt template and action texts, and builds a tiny model from the size options (``sft`` stage);
  ``vision_init`` starts the vision tower from a CLIP/SigLIP checkpoint instead (its sizes win);
* ``VLMPolicy(pretrained=name_or_dir)`` loads a transformers LLaVA-family checkpoint and its
  tokenizer (hub name, or a directory written by ``save``; ``VLMPolicy.load(dir)`` also restores
  the prompt options saved there).

Memory token masks drop the masked tokens from the sequence (shorter prompts, as pruning intends).
Visual tokens are cached per episode and frame (``vlm/frame_cache.py``); the model is built in
``vlm/model.py``, the answer decoded in ``vlm/decoding.py``, the prompt laid out in ``vlm/prompt.py``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F

import decovln.plugins.policies.vlm.model as vlm_model
from decovln.core.actions import ActionChunk, parse_actions
from decovln.core.atomic import atomic_write_json
from decovln.core.bases import resolve_pretrained
from decovln.core.distributed import local_rank
from decovln.core.interfaces import POLICIES, PolicyContext, TrainablePolicy
from decovln.core.types import FrameRecord, TrainingSample
from decovln.plugins.policies.vlm.decoding import greedy_answers, positions
from decovln.plugins.policies.vlm.frame_cache import FrameTokenCache
from decovln.plugins.policies.vlm.prompt import (
    SPECIAL_TOKENS,
    AnswerTrie,
    NavigationPrompt,
    action_tokens,
    template_texts,
)
from decovln.plugins.policies.vlm.vision import (
    pool_tokens,
    pooled_grid,
    preprocess,
    resize_mask,
    vision_features,
)

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}
OPTIONS_FILE = "decovln_policy.json"
IGNORE = -100


@POLICIES.register("vlm")
class VLMPolicy(TrainablePolicy):
    """The per-decision prompt (``packing=False``); ``policy=vlm`` with ``packing: true`` builds the
    sibling ``PackedVLMPolicy``. ``history_dropout`` and ``instruction_contrast`` are the packed sibling's
    training options (non-zero here is an error)."""

    training_options = ("history_dropout", "instruction_contrast")

    packed_sibling: ClassVar[type["VLMPolicy"] | None] = None  # PackedVLMPolicy, set where it is defined

    @classmethod
    def variant_for(cls, options: dict[str, Any]) -> type["VLMPolicy"]:
        """The class ``policy=vlm`` builds for ``options`` (``Registry.build``): the packed sibling for
        ``packing: true``."""
        return cls.packed_sibling if options.get("packing") and cls.packed_sibling is not None else cls

    @classmethod
    def key_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """As every trainable policy's, and ``packing: false`` (the per-decision prompt) left out: keys
        as before the option existed."""
        out = super().key_options(options)
        return {k: v for k, v in out.items() if not (k == "packing" and v is False)}

    @classmethod
    def trains_sequences(cls, options: dict[str, Any]) -> bool:
        """Whether the class ``options`` build (``variant_for``) trains on sequences."""
        return cls.variant_for(options).trains_on == "sequences"

    def __init__(
        self,
        corpus: Sequence[str] | None = None,
        pretrained: str | None = None,
        vocabulary: str = "words",
        pool: int = 1,
        history: int = 0,
        max_instruction_tokens: int = 512,
        instruction_position: str = "before",
        instruction_loss: float = 0.0,
        history_dropout: float = 0.0,
        instruction_contrast: float = 0.0,
        packing: bool = False,
        vision_init: str | None = None,
        image_size: int = 64,
        patch_size: int = 8,
        vision_hidden: int = 128,
        vision_layers: int = 2,
        vision_heads: int = 4,
        text_hidden: int = 256,
        text_layers: int = 4,
        text_heads: int = 4,
        text_kv_heads: int = 2,
        tokenizer_vocab_size: int = 1000,
        image_mean: Sequence[float] = (0.5, 0.5, 0.5),
        image_std: Sequence[float] = (0.5, 0.5, 0.5),
        dtype: str = "float32",
        device: str = "auto",
        seed: int = 0,
    ) -> None:
        if packing and self.trains_on != "sequences":
            raise ValueError("policy 'vlm': packing=true is PackedVLMPolicy (decovln.plugins.policies.vlm); "
                             "build it as PackedVLMPolicy(...) or through the registry (policy=vlm policy.packing=true)")
        if dtype not in DTYPES:
            raise ValueError(f"policy 'vlm': dtype={dtype!r}; valid: {', '.join(DTYPES)}")
        if pool < 1:
            raise ValueError(f"policy 'vlm': pool={pool} must be >= 1")
        if instruction_loss < 0:
            raise ValueError(f"policy 'vlm': instruction_loss={instruction_loss} must be >= 0 (0: answers only)")
        if not 0 <= history_dropout <= 1:
            raise ValueError(f"policy 'vlm': history_dropout={history_dropout} must be in [0, 1] (0: always the history)")
        if history_dropout and not packing:
            raise ValueError(f"policy 'vlm': history_dropout={history_dropout} hides the executed actions from a packed "
                             "decision; it needs packing=true")
        if instruction_contrast < 0:
            raise ValueError(f"policy 'vlm': instruction_contrast={instruction_contrast} must be >= 0 (0: no contrast term)")
        if instruction_contrast and not packing:
            raise ValueError(f"policy 'vlm': instruction_contrast={instruction_contrast} contrasts whole packed episodes; "
                             "it needs packing=true")
        if pretrained is not None and vision_init not in (None, "encoder"):
            raise ValueError(f"policy 'vlm': give pretrained={pretrained!r} or vision_init={vision_init!r}, not both")
        if pretrained is not None:
            vlm_model.check_base(pretrained, {
                "vocabulary": vocabulary, "pool": pool, "history": history, "max_instruction_tokens": max_instruction_tokens,
                "instruction_position": instruction_position, "text_hidden": text_hidden, "text_layers": text_layers,
                "text_heads": text_heads, "text_kv_heads": text_kv_heads, "tokenizer_vocab_size": tokenizer_vocab_size,
                "image_mean": list(image_mean), "image_std": list(image_std), "packing": bool(packing),
            })
            model, tokenizer = vlm_model.load_pretrained(resolve_pretrained(pretrained), DTYPES[dtype])
        elif corpus is None:
            raise ValueError(
                "policy 'vlm': give `corpus` (instruction texts to train the tokenizer on) for a new model, "
                "or `pretrained` (a checkpoint name or a directory written by VLMPolicy.save)"
            )
        else:
            from decovln.core.tokenizers import train_tokenizer

            tokenizer = train_tokenizer([*corpus, *template_texts(vocabulary, instruction_position)], tokenizer_vocab_size, SPECIAL_TOKENS,
                                        added_tokens=action_tokens(vocabulary))
            vision = (
                vlm_model.pretrained_vision(vision_init) if vision_init is not None
                else vlm_model.vision_config(image_size, patch_size, vision_hidden, vision_layers, vision_heads)
            )
            model = vlm_model.build_model(tokenizer, vision, text_hidden, text_layers, text_heads, text_kv_heads, seed)
            model.to(DTYPES[dtype])
        self.tokenizer = tokenizer
        self.prompt = NavigationPrompt(tokenizer, vocabulary, history, max_instruction_tokens, instruction_position)
        self.trie = AnswerTrie(self.prompt)
        self.pad_id = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else self.prompt.end_id
        vlm_model.freeze_unused_vision(model)
        if device == "auto":  # a data-parallel job's process takes its own GPU
            device = f"cuda:{local_rank()}" if torch.cuda.is_available() else "cpu"
        self._model = model.to(device).eval()
        vision = model.config.vision_config
        self.image_size, self.grid, self.pool = vision.image_size, vision.image_size // vision.patch_size, pool
        keeps_cls = model.config.vision_feature_select_strategy == "full" and vision.model_type in vlm_model.CLS_TOWERS
        self.prefix = 1 if keeps_cls else 0  # global tokens before each frame's patch grid
        self.frame_tokens = self.prefix + self.grid**2
        self.options: dict[str, Any] = {
            "vocabulary": vocabulary, "pool": pool, "history": history, "max_instruction_tokens": max_instruction_tokens,
            "instruction_position": instruction_position,
            "instruction_loss": float(instruction_loss), "image_mean": list(image_mean),
            "image_std": list(image_std), "dtype": dtype, "packing": bool(packing),
        }
        self.frame_cache = FrameTokenCache(self._features, self._pool_frame, self._memory_keep)
        self.frames_encoded = 0

    # ------------------------------------------------------------------ persistence
    @property
    def model(self) -> torch.nn.Module:
        return self._model

    def save(self, directory: str | Path, state_dict: dict[str, torch.Tensor] | None = None) -> None:
        """Weights (``state_dict`` in the policy's ``dtype`` when given), tokenizer and options."""
        directory = Path(directory)
        if state_dict is not None:
            state_dict = {k: v.to(DTYPES[self.options["dtype"]]) if v.is_floating_point() else v for k, v in state_dict.items()}
        self._model.save_pretrained(directory, state_dict=state_dict)
        self.tokenizer.save_pretrained(directory)
        atomic_write_json(directory / OPTIONS_FILE, self.options)

    @classmethod
    def load(cls, directory: str | Path, **overrides: Any) -> "VLMPolicy":
        """Rebuild from ``save``'s directory; ``overrides`` (e.g. ``device``) win over saved options."""
        options = json.loads((Path(directory) / OPTIONS_FILE).read_text())
        options = {**options, **overrides}
        return cls.variant_for(options)(pretrained=str(directory), **options)

    # ------------------------------------------------------------------ visual tokens
    def _vision(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``[N, H, W, 3]`` -> the vision tower's selected features ``[N, grid**2, hidden]``."""
        vision_dtype = next(self._model.model.vision_tower.parameters()).dtype
        pixels = preprocess(frames.to(self.device), self.image_size, self.options["image_mean"], self.options["image_std"])
        self.frames_encoded += len(frames)
        return vision_features(self._model, pixels.to(vision_dtype))

    def _features(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``[N, H, W, 3]`` -> projected tokens ``[N, grid**2, D]``."""
        return self._model.model.multi_modal_projector(self._vision(frames))

    @torch.no_grad()
    def frame_features(self, records: Sequence[FrameRecord]) -> np.ndarray:
        """The vision tower's features of the records' ``rgb`` (before the projector, which keeps
        training), float16 ``[N, grid**2, hidden]``, in batches."""
        self._inference_mode()
        frames = np.stack([r.rgb for r in records]) if len(records) else np.zeros((0, self.image_size, self.image_size, 3), np.uint8)
        out = [self._vision(torch.from_numpy(np.array(frames[i: i + 256]))).float().cpu().numpy()
               for i in range(0, len(frames), 256)]
        return np.concatenate(out).astype(np.float16) if out else np.zeros((0, self.frame_tokens, 0), np.float16)

    def frame_features_key(self) -> str:
        """The vision tower's weights, its feature layer and strategy, and the image preprocessing."""
        digest = hashlib.sha256(json.dumps([
            self.image_size, self.options["image_mean"], self.options["image_std"],
            self._model.config.vision_feature_layer, self._model.config.vision_feature_select_strategy,
        ]).encode())
        for name, tensor in self._model.model.vision_tower.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
        return digest.hexdigest()

    def _pool_frame(self, tokens: torch.Tensor) -> torch.Tensor:
        """One frame's tokens ``[T, D]`` as a memory frame keeps them (pooled patches)."""
        return pool_tokens(tokens[None], self.pool, self.prefix)[0]

    def _memory_keep(self, mask_row: np.ndarray | None) -> torch.Tensor:
        return resize_mask(mask_row, pooled_grid(self.grid, self.pool), self.prefix)

    def _cached_tokens(self, contexts: Sequence[PolicyContext]) -> list[list[torch.Tensor]]:
        """Per context: memory frames' kept tokens, then recent frames' tokens (prompt order)."""
        return self.frame_cache.tokens_for(contexts)

    # ------------------------------------------------------------------ sequences
    def _inputs(self, input_ids: torch.Tensor, visual: torch.Tensor) -> torch.Tensor:
        embeds = self._model.get_input_embeddings()(input_ids)
        slots = input_ids == self.prompt.image_id
        if int(slots.sum()) != len(visual):
            raise RuntimeError(f"policy 'vlm': {int(slots.sum())} image slots for {len(visual)} visual tokens")
        return embeds.masked_scatter(slots.unsqueeze(-1), visual.to(embeds.dtype))

    def _left_pad(self, rows: Sequence[Sequence[float]], value: float, dtype: torch.dtype = torch.long) -> torch.Tensor:
        width = max(len(r) for r in rows)
        return torch.tensor([[value] * (width - len(r)) + list(r) for r in rows], dtype=dtype)

    # ------------------------------------------------------------------ acting
    def reset(self, batch_size: int) -> None:
        self.frame_cache.clear()

    def end_episode(self, episode_id: str) -> None:
        self.frame_cache.end_episode(episode_id)

    def episode_nbytes(self, episode_id: str) -> int:
        """The episode's cached visual tokens."""
        return self.frame_cache.nbytes(episode_id)

    def _inference_mode(self) -> None:
        """``eval()`` once after training (it walks every module: a tenth of a small act)."""
        if self._model.training:
            self._model.eval()

    @torch.no_grad()
    def prepare(self, contexts: Sequence[PolicyContext]) -> None:
        """Encode the new frames now."""
        if not contexts:
            return
        self._inference_mode()
        self._cached_tokens(contexts)

    @torch.no_grad()
    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        if not contexts:
            return []
        self._inference_mode()
        tokens = self._cached_tokens(contexts)
        prompts = [
            self.prompt.prompt(
                c.episode.instruction.instruction_text,
                [len(t) for t in frame_tokens[: len(c.memory)]],
                [len(t) for t in frame_tokens[len(c.memory):]],
                c.actions,
            )
            for c, frame_tokens in zip(contexts, tokens)
        ]
        ids = self._left_pad(prompts, self.pad_id).to(self.device)
        mask = self._left_pad([[1] * len(p) for p in prompts], 0).to(self.device)
        embeds = self._inputs(ids, torch.cat([t for frame_tokens in tokens for t in frame_tokens]))
        answers = greedy_answers(self._model, self.trie, self.prompt.end_id, embeds, mask)
        return [parse_actions(self.prompt.decode(a), self.prompt.vocabulary) for a in answers]

    # ------------------------------------------------------------------ training
    def collate(self, samples: Sequence[TrainingSample]) -> dict[str, torch.Tensor]:
        full = self.frame_tokens
        cached = [s.recent_features is not None for s in samples]
        if any(cached) and not all(cached):
            raise ValueError("policy 'vlm': a batch mixes samples with cached frame features and samples with frames")
        ids, labels, weights, answers, frames, pooled, keep = [], [], [], [], [], [], []
        aux = self.options["instruction_loss"]
        for s in samples:
            if not s.target and s.answer is None:
                raise ValueError(f"policy 'vlm': sample {s.episode_id} t={s.t} has neither a target nor an answer")
            memory, recent = (s.memory_features, s.recent_features) if cached[0] else (s.memory_rgb, s.recent_rgb)
            masks = s.memory_token_mask
            if masks is not None and len(masks) != len(memory):
                raise ValueError(f"policy 'vlm': sample {s.episode_id} t={s.t}: token mask rows != memory frames")
            mem_keep = [self._memory_keep(None if masks is None else masks[i]) for i in range(len(memory))]
            prompt = self.prompt.prompt(s.instruction, [int(k.sum()) for k in mem_keep], [full] * len(recent), s.history)
            answer = self.prompt.answer(s.target) if s.answer is None else self.prompt.text_answer(s.answer)
            if s.answer is None and s.target_weights is not None:
                if len(s.target_weights) != len(s.target):
                    raise ValueError(f"policy 'vlm': sample {s.episode_id} t={s.t}: target_weights != target length")
                answer_weights = self.prompt.answer_weights(s.target, s.target_weights)
            else:
                answer_weights = [1.0] * len(answer)
            prompt_labels, prompt_weights = [IGNORE] * len(prompt), [0.0] * len(prompt)
            if aux:  # next-token prediction on the instruction's own tokens, beside the answer
                start, end = self.prompt.instruction_span(s.instruction, len(prompt))
                prompt_labels[start:end], prompt_weights[start:end] = prompt[start:end], [aux] * (end - start)
            ids.append(prompt + answer)
            labels.append(prompt_labels + answer)
            weights.append(prompt_weights + answer_weights)
            answers.append([False] * len(prompt) + [True] * len(answer))
            frames.extend([*memory, *recent])
            pooled.extend([True] * len(mem_keep) + [False] * len(recent))
            keep.extend([F.pad(k, (0, full - len(k))) for k in mem_keep])
            keep.extend([torch.ones(full, dtype=torch.bool)] * len(recent))
        return {
            "input_ids": self._left_pad(ids, self.pad_id),
            "attention_mask": self._left_pad([[1] * len(r) for r in ids], 0),
            "labels": self._left_pad(labels, IGNORE),
            "loss_weights": self._left_pad(weights, 0.0, torch.float32),
            "answer_mask": self._left_pad(answers, False, torch.bool),
            ("features" if cached[0] else "frames"): torch.from_numpy(np.stack(frames)),
            "frame_pooled": torch.tensor(pooled, dtype=torch.bool),
            "token_keep": torch.stack(keep),
        }

    def _batch_tokens(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        if "features" in batch:  # cached by frame_features: only the projector runs
            projector = self._model.model.multi_modal_projector
            feats = projector(batch["features"].to(next(projector.parameters()).dtype))
        else:
            feats = self._features(batch["frames"])
        is_pooled = batch["frame_pooled"]
        pooled = pool_tokens(feats[is_pooled], self.pool, self.prefix)
        rows, pooled_iter = [], iter(pooled)
        for frame, flag, keep in zip(feats, is_pooled.tolist(), batch["token_keep"]):
            tokens = next(pooled_iter) if flag else frame
            rows.append(tokens[keep[: len(tokens)]])
        return torch.cat(rows)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Weighted cross-entropy of the labelled tokens (in train mode the instruction's too, when
        ``instruction_loss`` > 0; in eval mode the answer only) and exact-answer accuracy: the sum of
        ``loss_terms`` (a term of weight 0, one the batch lacks, adds 0)."""
        terms, accuracy = self.loss_terms(batch)
        return sum(n / d.clamp(min=1e-12) for n, d in terms), accuracy

    def loss_terms(self, batch: dict[str, torch.Tensor]) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """The weighted cross-entropy as (sum over the labelled tokens, their weight)."""
        ids, mask, labels = batch["input_ids"], batch["attention_mask"], batch["labels"]
        answer = batch["answer_mask"]
        if not self._model.training:
            labels = labels.masked_fill(~answer, IGNORE)
        embeds = self._inputs(ids, self._batch_tokens(batch))
        labelled = labels != IGNORE
        keep = ids.shape[1] - int(labelled.float().argmax(1).min()) + 1
        out = self._model(inputs_embeds=embeds, attention_mask=mask, position_ids=positions(mask), logits_to_keep=keep,
                          use_cache=False)
        logits, target = out.logits[:, :-1].float(), labels[:, -(keep - 1):]
        loss = F.cross_entropy(logits.flatten(0, 1), target.flatten(), ignore_index=IGNORE, reduction="none")
        weights = batch["loss_weights"][:, -(keep - 1):].flatten() * (target.flatten() != IGNORE)
        scored = answer[:, -(keep - 1):]
        correct = ((logits.argmax(-1) == target) | ~scored).all(dim=1)
        return [((loss * weights).sum(), weights.sum())], correct.float().mean()

    def shard_units(self) -> list[torch.nn.Module]:
        """The decoder layers and the vision tower's encoder layers."""
        from transformers.modeling_layers import GradientCheckpointingLayer

        return [m for m in self._model.modules() if isinstance(m, GradientCheckpointingLayer)]

    def checkpoint_activations(self, enabled: bool) -> None:
        """transformers' gradient checkpointing of the same layers (non-reentrant: it composes with
        DDP and FSDP)."""
        if enabled:
            self._model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        else:
            self._model.gradient_checkpointing_disable()

    @classmethod
    def model_shape(cls, options: dict[str, Any], memory_frames: int, episode_steps: int):
        """``vlm/shape.py``: the model of ``options`` on the meta device."""
        from decovln.plugins.policies.vlm.shape import model_shape

        return model_shape(options, memory_frames, episode_steps)

    def parameter_groups(self, lr_lm: float, lr_vision: float | None) -> list[dict[str, Any]]:
        vision = list(self._model.model.vision_tower.parameters())
        if lr_vision is None:
            for p in vision:
                p.requires_grad_(False)
        vision_ids = {id(p) for p in vision}
        language = [p for p in self._model.parameters() if id(p) not in vision_ids and p.requires_grad]
        groups = [{"name": "language", "params": language, "lr": lr_lm}]
        trainable_vision = [p for p in vision if p.requires_grad]
        if trainable_vision:
            groups.append({"name": "vision", "params": trainable_vision, "lr": lr_vision})
        return groups
