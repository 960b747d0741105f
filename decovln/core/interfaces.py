"""Abstract interfaces of every plugin family and their registries.

Each family is one ABC plus one ``Registry``; a plugin subclasses the ABC and registers itself,
e.g. ``@MEMORY.register("amr")``. See CONTRIBUTING.md for a worked example.
"""

from __future__ import annotations

import enum
import os
from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from decovln.core.actions import Action, ActionChunk
from decovln.core.registry import Registry
from decovln.core.types import (
    AgentState,
    Episode,
    FrameRecord,
    MemorySelection,
    TrainingSample,
)

if TYPE_CHECKING:
    from decovln.core.model_shape import ModelShape


# --------------------------------------------------------------------------- scene semantics
@dataclass
class Room:
    """An axis-aligned room: ``bounds = (xmin, ymin, xmax, ymax)`` in ground-plane metres."""

    room_id: int
    room_type: str
    bounds: tuple[float, float, float, float]


@dataclass
class Doorway:
    position: tuple[float, float]
    rooms: tuple[int, int]
    width: float = 1.0


@dataclass
class SceneObject:
    object_id: int
    category: str
    color: str
    room_id: int
    position: tuple[float, float]
    size: tuple[float, float, float]


@dataclass
class SceneSemantics:
    """What a simulator tells episode generators and captioners about its current scene."""

    scene_id: str
    rooms: list[Room]
    doorways: list[Doorway]
    objects: list[SceneObject]

    def room_at(self, xy: Sequence[float]) -> Room | None:
        for room in self.rooms:
            x0, y0, x1, y1 = room.bounds
            if x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1:
                return room
        return None


# --------------------------------------------------------------------------- simulator
class Simulator(gym.Env, ABC):
    """A gymnasium ``Env`` over VLN-CE episodes.

    ``reset(options={"episode": episode})`` starts an episode (loading its scene); observations are
    dicts with ``rgb`` (uint8 HxWx3), ``depth`` (float32 HxWx1, metres), ``pose`` (x, y, heading),
    ``heading`` and ``step``; ``info`` of every step carries the metrics so far and ``collided``.
    Positions given to the distance methods are ground-plane ``(x, y)`` (see ``core.geometry``).

    ``forward_step`` (metres of one ``MOVE_FORWARD``) and ``turn_angle`` (degrees of one turn) are
    what core's kinematic look-ahead and the robot client plan with. ``runtime_options``: the
    constructor options that change how episodes are stepped but not the scenes, left out of the
    episode cache key.
    """

    forward_step: float
    turn_angle: float
    runtime_options: ClassVar[tuple[str, ...]] = ()

    @property
    @abstractmethod
    def episode(self) -> Episode | None: ...

    @property
    @abstractmethod
    def agent_state(self) -> AgentState: ...

    @abstractmethod
    def set_agent_state(self, state: AgentState) -> dict[str, Any]:
        """Teleport the agent (same episode) and return the new observation."""

    @abstractmethod
    def scene_ids(self, split: str) -> list[str]:
        """Scene ids of a split (``train``, ``val_seen`` shares train scenes, ``val_unseen``)."""

    @abstractmethod
    def load_scene(self, scene_id: str) -> SceneSemantics:
        """Make ``scene_id`` current (without starting an episode) and return its semantics."""

    @abstractmethod
    def semantics(self) -> SceneSemantics: ...

    @abstractmethod
    def sample_navigable_point(self, rng: np.random.Generator) -> np.ndarray: ...

    @abstractmethod
    def is_navigable(self, xy: Sequence[float]) -> bool: ...

    @abstractmethod
    def shortest_path(self, start: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """Waypoints ``[N, 2]`` from start to goal on the current scene (empty if unreachable)."""

    @abstractmethod
    def geodesic_distance(self, position: Sequence[float], goal: Sequence[float]) -> float:
        """Geodesic metres; ``inf`` when unreachable, never NaN. Field per goal is cached."""

    @abstractmethod
    def distance_to_path(self, position: Sequence[float], path: np.ndarray) -> float:
        """min over the path of the geodesic distance (one field seeded on the whole path, cached)."""

    @abstractmethod
    def render_frame(self, state: AgentState) -> dict[str, np.ndarray]:
        """Render ``rgb``, ``depth`` and ``segmentation`` at an arbitrary pose of the current scene."""

    def set_observations(self, render: bool) -> None:
        """Whether the observations from the next ``reset`` on carry rendered frames (``False``: frames
        of the same shape left black, for a policy that reads none); the default renders always."""

    def set_step_noise(self, forward: float, turn: float) -> None:
        """Standard deviations of the noise added to each move from now on: ``forward`` metres per
        forward step, ``turn`` degrees per turn (``0, 0``: exact steps)."""
        if forward or turn:
            raise NotImplementedError(
                f"simulator {type(self).__name__} has no step noise (Simulator.set_step_noise); "
                f"set collect.forward_noise=0 collect.turn_noise=0 (and ecf.*) or implement it"
            )

    def move_continuous(self, forward: float, turn: float, lateral: float = 0.0,
                        observe: bool = False) -> tuple[dict[str, Any] | None, dict[str, Any]]:
        """Move the agent by a small displacement in its own frame (``forward`` and ``lateral``
        metres, left positive; ``turn`` radians, CCW positive), as a continuous-control robot base does
        over one control tick, with the simulator's collision handling. Returns ``(observation, info)``:
        the observation (as ``step``'s) only when ``observe``, else ``None``; ``info`` as ``step``'s
        (``collided``, ``distance_to_goal``, ...). Does not count as an action step."""
        raise NotImplementedError(
            f"simulator {type(self).__name__} has no continuous motion (Simulator.move_continuous); "
            "the robot client needs it (robot.execution=pose or actions)"
        )

    def navigation_map(self) -> tuple[np.ndarray, tuple[float, float, float, float]] | None:
        """``(blocked, (xmin, ymin, xmax, ymax))`` of the current scene for pictures, if it has one."""
        return None


# --------------------------------------------------------------------------- datasets
class EpisodeDataset(ABC):
    """Yields the episodes of a split. Generative datasets use the simulator's scenes."""

    @abstractmethod
    def episodes(self, split: str, simulator: Simulator | None = None) -> list[Episode]: ...

    def source(self, split: str) -> str | None:
        """The file a split is read from, named in errors about its episodes (``None``: generated)."""
        return None


# --------------------------------------------------------------------------- encoders
class Encoder(ABC):
    """Image and text encoder into one space; outputs are unit-norm float32 ``[N, dim]``."""

    dim: int

    @abstractmethod
    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        """``images``: uint8 ``[N, H, W, 3]``."""

    @abstractmethod
    def encode_texts(self, texts: Sequence[str]) -> torch.Tensor: ...

    def encode_frames(self, images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor | None]:
        """What the loop records of each frame: the embedding ``[N, dim]`` and the depth this encoder
        estimates from the RGB alone, metres ``[N, g, g]`` (cell means), or ``None`` if it estimates none."""
        return self.encode_images(images), None

    def vision_checkpoint(self) -> str | None:
        """A transformers checkpoint (folder or hub name) holding this encoder's image tower, from
        which a policy with ``vision_init: encoder`` starts its vision tower; ``None``: there is none."""
        return None


class TrainableEncoder(Encoder):
    """An encoder trained here by ``task=pretrain_encoder`` on (frame, caption) pairs.

    ``pretrain_options`` are its training settings (from its config node, see
    ``decovln.pipeline.graph.encoder``); ``prepare`` builds what depends on the text corpus (a tokenizer) and
    initialises the weights; ``pretrain_loss`` is the training objective on one batch.
    """

    pretrain_options: dict[str, Any]

    @abstractmethod
    def prepare(self, texts: Sequence[str]) -> None: ...

    @abstractmethod
    def module(self) -> torch.nn.Module:
        """The trainable parameters' owner (put in train/eval mode by the trainer)."""

    @abstractmethod
    def pretrain_loss(self, images: np.ndarray, texts: Sequence[str],
                      depth: np.ndarray | None = None) -> torch.Tensor:
        """The image–text contrastive loss of (uint8 ``[N, H, W, 3]`` frame, caption) pairs, plus the
        encoder's dense depth term when ``depth`` (float32 ``[N, H, W, 1]`` metres) is given and it
        has one."""

    @abstractmethod
    def save(self, directory: str | os.PathLike) -> None: ...

    @abstractmethod
    def load(self, directory: str | os.PathLike) -> None: ...


# --------------------------------------------------------------------------- memory
RECENT_FRAMES = 4
"""The newest frames (the current one included) the loop gives the policy apart from the memory."""


def check_replay_steps(steps: Iterable[int], frames: Sequence[FrameRecord]) -> None:
    """``MemoryStrategy.replay``'s steps must name frames it is given."""
    bad = sorted(t for t in steps if not 0 <= t < len(frames))
    if bad:
        raise ValueError(f"replay: steps {bad[:5]} are not frames of the {len(frames)} given (t = 0..{len(frames) - 1})")


class MemoryStrategy(ABC):
    """Chooses the historical memory frames of one episode.

    The loop calls ``reset`` at the start of an episode, ``observe`` on every frame (in time order,
    ``record.t`` = index in the episode's history) and ``select`` at every chunk boundary. The
    ``RECENT_FRAMES`` most recent frames are not part of the memory; they go to the policy
    separately. ``recent_window`` is how many newest frames the strategy leaves out; the loop
    refuses a strategy whose window differs from ``RECENT_FRAMES`` (frames would be lost or shown twice).

    ``needs_all_frames``: a later ``select`` may return any frame seen so far (uniform sampling over
    the whole history, full AMR), so the loop holds every frame of the episode. A bounded strategy
    sets it ``False`` and implements ``live_frames``; the loop then drops every other frame outside
    the recent window, and its memory stays flat in episode length.
    """

    requires_depth: ClassVar[bool] = False
    recent_window: int = RECENT_FRAMES
    needs_all_frames: bool = True
    k: int

    @abstractmethod
    def reset(self, instruction_embedding: torch.Tensor | None) -> None: ...

    @abstractmethod
    def observe(self, record: FrameRecord) -> None: ...

    @abstractmethod
    def select(self) -> MemorySelection: ...

    @property
    @abstractmethod
    def nbytes(self) -> int:
        """Bytes the strategy holds for the current episode (what grows with its length)."""

    def live_frames(self) -> Iterable[int]:
        """The observed frames (``t``) that a later ``select`` may still return; asked after every
        ``observe`` when ``needs_all_frames`` is ``False``."""
        raise NotImplementedError(f"{type(self).__name__} sets needs_all_frames = False but has no live_frames()")

    def replay(self, frames: Sequence[FrameRecord], steps: Iterable[int]) -> dict[int, MemorySelection]:
        """The selection after frame ``t`` for each ``t`` of ``steps``, with ``frames`` (``frames[t].t
        == t``) arriving from the reset the caller made: how training replays a recorded episode.
        Observes and selects frame by frame; a strategy may compute the selections at once, but must
        return what that loop returns (``decovln.testing.check_memory`` compares)."""
        wanted = set(steps)
        check_replay_steps(wanted, frames)
        out: dict[int, MemorySelection] = {}
        for record in frames[: max(wanted, default=-1) + 1]:
            self.observe(record)
            if record.t in wanted:
                out[record.t] = self.select()
        return out


# --------------------------------------------------------------------------- policies
@dataclass
class PolicyContext:
    """Everything a policy may look at for one decision of one episode.

    ``actions`` are the actions executed so far in the episode (``t`` of them), oldest first.
    ``held_frames``: the frames (``t``) the loop still holds; later contexts of the episode show
    only these or newer frames, so a policy may drop what it cached for any other (``None``: any
    past frame may come back, as with a memory strategy that ``needs_all_frames``).
    """

    episode: Episode
    t: int
    state: AgentState
    memory: list[FrameRecord]
    recent: list[FrameRecord]
    actions: Sequence[int] = ()
    memory_token_mask: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    expert_action: Action | None = None
    held_frames: frozenset[int] | None = None


class Policy(ABC):
    """Maps a batch of contexts to one action chunk each.

    ``needs_expert``: the loop fills ``PolicyContext.expert_action`` (reference policies).
    ``blind``: the policy reads no frame and no memory (random, forward, the expert): the loop has the
    simulator render nothing, encodes nothing and runs no memory strategy for it, except in episodes
    whose frames are kept (videos) or that a hook records (rendered and encoded; a memory only for a
    hook that ``needs_memory``).
    ``sees_every_frame``: the loop asks the policy at every step at which it would decide, also when a
    hook overrides the action there (DAgger's expert steps), so a recurrent policy reads every frame.
    """

    needs_expert: ClassVar[bool] = False
    sees_every_frame: ClassVar[bool] = False
    blind: ClassVar[bool] = False

    def reset(self, batch_size: int) -> None:
        """Called before a batch of episodes starts."""

    def end_episode(self, episode_id: str) -> None:
        """Called by the loop when an episode ends (a policy may drop what it cached for it)."""

    def episode_nbytes(self, episode_id: str) -> int:
        """Bytes the policy holds for the episode between decisions (cached tokens, keys and values),
        counted in a served session's byte budget; 0 (the default): nothing."""
        return 0

    def prepare(self, contexts: Sequence[PolicyContext]) -> None:
        """Called by a loop that has time between a frame and the next decision (the server, while
        the robot moves), with each episode's context so far and no memory selection: the policy may
        compute now what only the new frames and actions decide (encoded frames, their keys and
        values), so the ``act`` that follows does less. ``act`` gives the same chunks either way;
        the default does nothing."""

    @abstractmethod
    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]: ...


class TrainablePolicy(Policy):
    """A policy that ``decovln.pipeline.training`` can fine-tune on ``TrainingSample``s.

    ``model`` holds every trainable parameter; batches are dicts of tensors (Lightning moves them).
    ``trains_on``: ``"chunks"`` (one sample per decision, ``decovln.pipeline.graph.demos.ChunkSamples``),
    ``"episodes"`` (one sample per demo episode with a target per step, ``EpisodeSamples``, for
    recurrent policies; they need ``frame_features``) or ``"sequences"`` (one stream-packed
    ``EpisodeSequence`` per episode holding all of its chunk decisions, ``SequenceSamples``). A class
    sets it, or an instance, when an option decides. ``training_options``: the options that act only
    while training (a regulariser), not on what trained weights decide: the keys of rollouts leave
    them out, and the SFT's key holds one only when it is set (not 0, false or null).
    ``min_batch_size``: the fewest samples a training batch must hold (a loss that compares the
    samples of a batch needs two).
    """

    trains_on: str = "chunks"
    training_options: tuple[str, ...] = ()
    min_batch_size: int = 1

    @property
    @abstractmethod
    def model(self) -> torch.nn.Module: ...

    @property
    def device(self) -> torch.device:
        """Where the model's parameters live (batches are moved there)."""
        return next(self.model.parameters()).device

    @abstractmethod
    def collate(self, samples: Sequence[TrainingSample]) -> dict[str, torch.Tensor]:
        """Batch (already augmented) samples into CPU tensors."""

    @abstractmethod
    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean cross-entropy on the action text, fraction of chunks predicted exactly)``."""

    def loss_terms(self, batch: dict[str, torch.Tensor]) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """The training loss as ratios, ``([(numerator, denominator), ...], accuracy)``: the loss is
        the sum of numerator / denominator (a weighted sum over labelled tokens, over their weight).
        A data-parallel fit divides each numerator by its denominator summed over the ranks, so that
        ranks holding shares of a batch step as one process on the whole batch; the terms must be the
        same list on every rank (a zero pair for one that a batch lacks). Default: ``loss`` as one
        term of weight 1 (each rank's share then weighs the same, whatever it holds)."""
        loss, accuracy = self.loss(batch)
        return [(loss, torch.ones((), device=loss.device))], accuracy

    @abstractmethod
    def parameter_groups(self, lr_lm: float, lr_vision: float | None) -> list[dict[str, Any]]:
        """AdamW groups; ``lr_vision=None`` freezes the vision tower (no grads, no group)."""

    def shard_units(self) -> list[torch.nn.Module]:
        """The blocks of ``model`` that a sharded fit (``trainer=fsdp``) gathers one at a time (its
        transformer layers); ``[]`` (the default): the whole model is one unit."""
        return []

    def checkpoint_activations(self, enabled: bool) -> None:
        """Recompute the layers' activations in the backward pass instead of keeping them
        (``trainer.activation_checkpointing``); the default has no such layers."""
        raise ValueError(f"trainer.activation_checkpointing=true: policy {type(self).__name__} cannot recompute "
                         "its activations; set it to false")

    @classmethod
    def key_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """The policy's options (its resolved config node) as its SFT's cache key holds them: all of
        them but its ``training_options`` that are unset (0, false or null: keys as before the option
        existed). A class whose options left other defaults out of its keys extends this."""
        return {k: v for k, v in options.items() if k not in cls.training_options or v}

    @classmethod
    def trains_sequences(cls, options: dict[str, Any]) -> bool:
        """Whether ``options`` build a policy that trains on stream-packed sequences (so it reads
        ``sft.sequence_batch_size``); the class's ``trains_on`` by default."""
        return cls.trains_on == "sequences"

    @classmethod
    def model_shape(cls, options: dict[str, Any], memory_frames: int, episode_steps: int) -> ModelShape | None:
        """The model that ``options`` (the policy's config node) build, from the config alone: built
        on the meta device (no weights, no download) and described for the memory plan
        (``decovln.pipeline.training.plan``); ``memory_frames``: the memory strategy's frames per
        decision; ``episode_steps``: the steps of a training episode, for a policy that trains on
        whole episodes. ``None`` (the default): no plan for this policy."""
        return None

    def frame_features(self, records: Sequence[FrameRecord]) -> np.ndarray | None:
        """What the policy's frozen frame encoder makes of each frame (a vision tower's output of
        ``rgb``, or features of the loop's ``embedding`` and ``depth``), ``[N, ...]``, computed once
        per demo frame before training and given back in ``TrainingSample.*_features`` (so a training
        step skips the encoder); ``None``: this policy does not cache (the default)."""
        return None

    def frame_features_key(self) -> str | None:
        """An identity of the frame encoder behind ``frame_features`` (its weights and input
        options): policies with equal keys give equal features of the same frames, so a process
        computes a store's features once for all of them. ``None`` (the default): never reused."""
        return None

    @abstractmethod
    def save(self, directory: str | Path, state_dict: dict[str, torch.Tensor] | None = None) -> None:
        """Write weights and whatever ``load`` needs into ``directory``; ``state_dict``: the weights to
        write instead of the model's own (a sharded model's, gathered to one process)."""

    @classmethod
    @abstractmethod
    def load(cls, directory: str | Path, **overrides: Any) -> "TrainablePolicy":
        """Rebuild a policy that ``save`` wrote (e.g. ``POLICIES.get(name).load(dir)``)."""


# --------------------------------------------------------------------------- experts
class Expert(ABC):
    """Oracle action from any state of an episode (also off the reference path)."""

    @abstractmethod
    def next_action(self, simulator: Simulator, state: AgentState, episode: Episode) -> Action: ...


# --------------------------------------------------------------------------- correction
class StepLabel(enum.Enum):
    """What a correction strategy does with one visited state."""

    SKIP = "skip"      # not stored (e.g. on the reference path)
    STORE = "store"    # stored with the expert's label
    ABORT = "abort"    # the episode ends here, nothing stored


class CorrectionStrategy(ABC):
    """Which states of a policy rollout become expert-labelled training pairs.

    The ``ecf`` stage runs the one loop with ``per_step=True``; before every action it measures the
    deviation ``DM`` from the reference path and asks ``label``; ``expert_acts`` says whether the
    expert's action replaces the policy's at that step (DAgger's β mixing). ``iterations`` rounds of
    collect → fine-tune are run, the data aggregated over rounds (``decovln.pipeline.graph.correction``).
    """

    iterations: int = 1

    @property
    def region(self) -> tuple[float, float] | None:
        """``(on-path tolerance, outer radius)`` in metres of the deviation band whose states this
        strategy stores, reported in the collection statistics; ``None``: it has no such band (the
        statistics use ``ecf.stats_on_path_tolerance`` and ``ecf.stats_tau``)."""
        return None

    @abstractmethod
    def label(self, distance_to_path: float) -> StepLabel: ...

    def expert_acts(self, iteration: int, episode_id: str, t: int) -> bool:
        """Whether the expert's action is executed at step ``t`` of round ``iteration`` (1-based)."""
        return False


# --------------------------------------------------------------------------- registries
SIMULATORS: Registry[Simulator] = Registry("simulator", Simulator)
DATASETS: Registry[EpisodeDataset] = Registry("dataset", EpisodeDataset)
ENCODERS: Registry[Encoder] = Registry("encoder", Encoder)
MEMORY: Registry[MemoryStrategy] = Registry("memory", MemoryStrategy)
POLICIES: Registry[Policy] = Registry("policy", Policy)
EXPERTS: Registry[Expert] = Registry("expert", Expert)
CORRECTIONS: Registry[CorrectionStrategy] = Registry("correction", CorrectionStrategy)

FAMILIES: dict[str, Registry[Any]] = {
    r.family: r for r in (SIMULATORS, DATASETS, ENCODERS, MEMORY, POLICIES, EXPERTS, CORRECTIONS)
}
