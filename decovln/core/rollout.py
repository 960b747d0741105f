"""The one observe → remember → reason → act loop.

``rollout`` drives a batch of simulators ("slots") through a queue of episodes. Every frame is
encoded once and observed by the slot's memory strategy; at every chunk boundary the memory is
asked for its selection and the policy, batched over all slots waiting for a decision, returns one
action chunk per slot, whose actions are then stepped one by one. Evaluation, demonstration
collection, correction-data collection and deployment all run through this function; what differs
is the policy and the ``RolloutHook``s that watch (or abort) episodes.

The loop's pieces that do not depend on who moves the body are public, so the policy server
(``decovln.serve``) runs the very same steps on frames streamed by a robot: ``begin`` (a fresh
episode state, its memory reset with the instruction), ``observe`` (encode each new frame once and
hand it to the memory), ``decide`` (memory selection, the policy's context, one chunk per state)
and ``score_episode`` (the VLN-CE metrics of a trajectory).

The loop holds only the frames someone can still ask for: the ``RECENT_FRAMES`` newest, and those a
later ``select`` of the memory strategy may return (``MemoryStrategy.live_frames``). Every frame is
kept when the strategy ``needs_all_frames``, a hook ``needs_all_frames`` (demo and correction
recording), the episode's frames are kept for a video (``keep_frames``) or ``keep_all_frames`` is set;
otherwise a bounded strategy's episode costs the same memory at step 50 and at step 5,000.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from decovln.core.actions import Action, ActionChunk
from decovln.core.geometry import position_to_xy
from decovln.core.interfaces import RECENT_FRAMES, Encoder, Expert, MemoryStrategy, Policy, PolicyContext, Simulator
from decovln.core.metrics import episode_metrics, path_length
from decovln.core.types import AgentState, Episode, FrameRecord, MemorySelection


@dataclass
class EpisodeResult:
    episode_id: str
    metrics: dict[str, float]
    trajectory: np.ndarray
    actions: list[int]
    decisions: int
    parse_failures: int
    aborted: bool = False
    frames: list[np.ndarray] | None = None
    ended_by: str = "stop"  # "stop" (the policy stopped), "limit" (a step limit), "abort" (a hook)
    memory_bytes: int = 0  # peak over decisions: the memory strategy's bytes plus the frames the loop held
    select_s: float = 0.0  # time spent in memory.select, summed over the decisions

    def record(self) -> dict[str, Any]:
        """The per-episode JSONL record (besides ``episode_id``): the metrics, how the episode ended,
        the peak ``memory_bytes`` and the mean selection time per decision ``select_ms``."""
        return {
            **self.metrics,
            "decisions": self.decisions,
            "parse_failures": self.parse_failures,
            "aborted": self.aborted,
            "ended_by": self.ended_by,
            "memory_bytes": self.memory_bytes,
            "select_ms": 1000.0 * self.select_s / max(1, self.decisions),
        }


class FrameHistory:
    """The frames of one episode by time ``t``; ``len`` counts every frame observed, dropped or not."""

    def __init__(self) -> None:
        self._frames: dict[int, FrameRecord] = {}
        self._count = 0
        self.nbytes = 0  # of the arrays of the frames held now

    def __len__(self) -> int:
        return self._count

    @property
    def retained(self) -> int:
        """How many frames are held now."""
        return len(self._frames)

    def append(self, record: FrameRecord) -> None:
        self._frames[self._count] = record
        self._count += 1
        self.nbytes += frame_nbytes(record)

    def __getitem__(self, t: int) -> FrameRecord:
        if t < 0:
            t += self._count
        try:
            return self._frames[t]
        except KeyError:
            raise IndexError(
                f"frame t={t} of {self._count} is not held by the loop: a memory strategy whose select() may "
                "return it must list it in live_frames() or set needs_all_frames = True"
            ) from None

    def held(self) -> frozenset[int]:
        """The ``t`` of every frame held now."""
        return frozenset(self._frames)

    def recent(self, n: int = RECENT_FRAMES) -> list[FrameRecord]:
        """The ``n`` newest frames, oldest first."""
        return [self._frames[t] for t in range(max(0, self._count - n), self._count)]

    def all(self) -> list[FrameRecord]:
        """Every frame of the episode (only while none was dropped)."""
        if len(self._frames) != self._count:
            raise RuntimeError(f"the loop dropped {self._count - len(self._frames)} frames of this episode; "
                               "a hook that reads every frame must set needs_all_frames = True")
        return [self._frames[t] for t in range(self._count)]

    def release(self) -> None:
        """Drop every held frame (the episode is over); ``len`` still counts them."""
        self._frames.clear()
        self.nbytes = 0

    def keep_only(self, live: Iterable[int]) -> None:
        """Drop every frame that is neither in ``live`` nor among the ``RECENT_FRAMES`` newest."""
        keep = set(live)
        keep.update(range(max(0, self._count - RECENT_FRAMES), self._count))
        for t in [t for t in self._frames if t not in keep]:
            self.nbytes -= frame_nbytes(self._frames.pop(t))


def frame_nbytes(record: FrameRecord) -> int:
    """Bytes of a frame's arrays: RGB, depth, embedding and depth estimate."""
    arrays = (record.rgb, record.depth, record.embedding, record.depth_estimate)
    return sum(int(a.nbytes) for a in arrays if a is not None)


@dataclass
class SlotState:
    """One running episode."""

    episode: Episode
    memory: MemoryStrategy | None
    history: FrameHistory = field(default_factory=FrameHistory)
    keep_all_frames: bool = True  # False: frames no one can ask for again are dropped
    trajectory: list[np.ndarray] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)  # the expert's action at each step, -1 where not asked
    pending: deque[Action] = field(default_factory=deque)
    label: int = -1  # the expert's action for the next step, when the last decision asked it
    override: Action | None = None  # set by a hook: executed next instead of the policy's action (DAgger's beta)
    info: dict[str, Any] = field(default_factory=dict)
    decisions: int = 0
    parse_failures: int = 0
    memory_bytes: int = 0  # peak over decisions (EpisodeResult.memory_bytes)
    select_s: float = 0.0
    stopped: bool = False
    aborted: bool = False
    done: bool = False
    selection: MemorySelection | None = None
    encoded: bool = True  # False: the loop does not encode the episode's frames (a blind policy's)

    @property
    def t(self) -> int:
        return len(self.history) - 1


class RolloutHook:
    """Watches episodes; ``on_decision`` returning ``False`` aborts the episode (e.g. trust region),
    and setting ``state.override`` makes the agent execute that action next instead of the policy's
    (the rest of the policy's chunk is dropped). A hook that reads every frame of an episode
    (``state.history.all()``, e.g. to record it) sets ``needs_all_frames``; one that reads the
    slot's memory strategy (``state.memory``) sets ``needs_memory`` (a blind policy's episode has a
    memory only then, or when its frames are kept for a video)."""

    needs_all_frames: ClassVar[bool] = False
    needs_memory: ClassVar[bool] = False

    def on_start(self, slot: int, state: SlotState, sim: Simulator) -> None:
        """After reset, with the first frame observed."""

    def on_decision(self, slot: int, state: SlotState, sim: Simulator) -> bool:
        """Before the agent acts from ``state.t``; return ``False`` to abort the episode here."""
        return True

    def on_end(self, slot: int, state: SlotState, result: EpisodeResult, sim: Simulator) -> None:
        """After the episode ends."""


def rollout(
    sims: Sequence[Simulator],
    episodes: Iterable[Episode],
    policy: Policy,
    make_memory: Callable[[], MemoryStrategy] | None,
    encoder: Encoder | None = None,
    expert: Expert | None = None,
    hooks: Sequence[RolloutHook] = (),
    keep_frames: Callable[[Episode], bool] = lambda e: False,
    on_result: Callable[[EpisodeResult], None] | None = None,
    per_step: bool = False,
    step_limit: int | None = None,
    keep_all_frames: bool = False,
    action_steps: int | None = None,
) -> list[EpisodeResult]:
    """Run every episode to its end and return the results in completion order.

    ``make_memory`` builds one memory strategy per episode (``None``: no historical memory).
    ``per_step``: hooks see every step (``on_decision`` before each action, as the trust-region
    algorithm needs), not only chunk boundaries; the policy still decides at chunk boundaries.
    ``step_limit``: an episode ends after this many actions (besides the simulator's own limit).
    ``keep_all_frames``: hold every frame of every episode (for comparison; see the module docstring).
    ``action_steps``: execute at most this many actions of each chunk, then decide again (receding
    horizon, LeRobot's ``n_action_steps``); ``None``: the whole chunk.
    """
    if action_steps is not None and int(action_steps) < 1:
        raise ValueError(f"action_steps={action_steps}: must be >= 1 (or None for the whole chunk)")
    hooks_need_frames = keep_all_frames or any(h.needs_all_frames for h in hooks)
    hooks_need_memory = any(h.needs_memory for h in hooks)
    blind = policy.blind and not (hooks_need_frames or hooks_need_memory)
    queue = deque(episodes)
    slots: list[SlotState | None] = [None] * len(sims)
    results: list[EpisodeResult] = []
    policy.reset(len(sims))

    def start(i: int) -> None:
        if not queue:
            slots[i] = None
            return
        episode = queue.popleft()
        video = keep_frames(episode)
        keep_all = hooks_need_frames or video
        sees = keep_all or not blind  # a blind policy's episode renders, encodes and remembers nothing
        remembers = not policy.blind or video or hooks_need_memory  # (each implies sees) recorded demos: no memory
        sims[i].set_observations(sees)
        obs, info = sims[i].reset(options={"episode": episode})
        memory = make_memory() if make_memory is not None and remembers else None
        state = begin(episode, memory, encoder if sees else None, info, keep_all)
        state.encoded = sees
        slots[i] = state
        observe([state], [obs], encoder)
        state.trajectory.append(np.asarray(sims[i].agent_state.position, dtype=np.float64).copy())
        for hook in hooks:
            hook.on_start(i, state, sims[i])

    def finish(i: int) -> None:
        state = slots[i]
        assert state is not None
        result = _result(state, sims[i], keep_frames(state.episode))
        policy.end_episode(state.episode.episode_id)
        for hook in hooks:
            hook.on_end(i, state, result, sims[i])
        results.append(result)
        if on_result is not None:
            on_result(result)
        start(i)

    for i in range(len(sims)):
        start(i)
    while any(s is not None for s in slots):
        active = [i for i, s in enumerate(slots) if s is not None]
        for i in active:
            state = slots[i]
            if (per_step or not state.pending) and not all(h.on_decision(i, state, sims[i]) for h in hooks):
                state.aborted = state.done = True
        deciding = [i for i in active if not slots[i].done and _asks_policy(slots[i], policy)]
        if deciding:
            _decide([slots[i] for i in deciding], [sims[i] for i in deciding], policy, expert, action_steps)
        for i in active:
            state = slots[i]
            if state.override is not None:
                state.pending.clear()
                state.pending.append(state.override)
                state.override = None
        stepping = [i for i in active if not slots[i].done]
        observations = []
        for i in stepping:
            state = slots[i]
            action = state.pending.popleft()
            obs, _, terminated, truncated, info = sims[i].step(int(action))
            state.actions.append(int(action))
            state.labels.append(state.label)
            state.label = -1
            state.info = info
            state.trajectory.append(np.asarray(sims[i].agent_state.position, dtype=np.float64).copy())
            state.stopped = action == Action.STOP
            limited = step_limit is not None and len(state.actions) >= step_limit
            state.done = bool(terminated or truncated or state.stopped or limited)
            observations.append(obs)
        observe([slots[i] for i in stepping], observations, encoder)
        for i in active:
            if slots[i].done:
                finish(i)
    return results


def _asks_policy(state: SlotState, policy: Policy) -> bool:
    """The policy decides when its chunk is used up and no hook overrides the next action; a policy
    that ``sees_every_frame`` decides at an overridden step too (its action is then discarded)."""
    if state.override is not None:
        return policy.sees_every_frame
    return not state.pending


def begin(episode: Episode, memory: MemoryStrategy | None, encoder: Encoder | None,
          info: dict[str, Any] | None = None, keep_all_frames: bool = False) -> SlotState:
    """A fresh episode state; ``memory`` (``None``: no historical memory) is reset with the
    instruction's embedding (``None`` without an encoder). Every frame is kept when
    ``keep_all_frames`` or the memory ``needs_all_frames``; otherwise only the live ones."""
    if memory is not None:
        text = episode.instruction.instruction_text
        memory.reset(None if encoder is None else encoder.encode_texts([text])[0])
    keep_all = keep_all_frames or (memory is not None and memory.needs_all_frames)
    return SlotState(episode=episode, memory=memory, info=dict(info or {}), keep_all_frames=keep_all)


def observe(states: Sequence[SlotState], observations: Sequence[dict[str, Any]], encoder: Encoder | None) -> None:
    """Append each new frame (``rgb``, ``pose``, optional ``depth``) to its state's history, encoded
    once (in one batch), and hand it to the state's memory."""
    if not states:
        return
    embeddings, estimates = [None] * len(states), [None] * len(states)
    encoded = [i for i, s in enumerate(states) if s.encoded]
    if encoder is not None and encoded:
        emb, est = encoder.encode_frames(np.stack([observations[i]["rgb"] for i in encoded]))
        emb, est = emb.cpu().numpy(), None if est is None else est.cpu().numpy()
        for j, i in enumerate(encoded):
            embeddings[i], estimates[i] = emb[j], None if est is None else est[j]
    for state, obs, emb, est in zip(states, observations, embeddings, estimates):
        pose = tuple(float(v) for v in obs["pose"])
        record = FrameRecord(t=len(state.history), rgb=obs["rgb"], depth=obs.get("depth"), pose=pose, embedding=emb,
                             depth_estimate=est)
        state.history.append(record)
        if state.memory is not None:
            state.memory.observe(record)
        if not state.keep_all_frames:
            state.history.keep_only(state.memory.live_frames() if state.memory is not None else ())


def decide(states: Sequence[SlotState], agent_states: Sequence[AgentState], policy: Policy,
           expert_actions: Sequence[Action | None] | None = None,
           timings: dict[str, float] | None = None) -> list[ActionChunk]:
    """One decision per state: the memory's selection, the policy's context at ``agent_states``
    (with the expert's action where given), one batched ``policy.act``. Counts decisions and parse
    failures, and per state its selection time and peak memory (the strategy's ``nbytes`` plus the
    frames the loop holds); ``timings`` (if given) receives ``select_s`` and ``generate_s``."""
    start = time.perf_counter()
    selections = [_select(state) for state in states]
    selected = time.perf_counter()
    contexts = []
    for state, agent, selection, expert_action in zip(
            states, agent_states, selections, expert_actions or [None] * len(states)):
        state.selection = selection
        contexts.append(_context(state, agent, selection, expert_action))
    chunks: list[ActionChunk] = policy.act(contexts)
    if timings is not None:
        timings["select_s"] = selected - start
        timings["generate_s"] = time.perf_counter() - selected
    for state, chunk in zip(states, chunks):
        state.decisions += 1
        state.parse_failures += int(chunk.malformed)
    return chunks


def prepare(states: Sequence[SlotState], agent_states: Sequence[AgentState], policy: Policy) -> None:
    """Between decisions: ``policy.prepare`` on each state's context so far, without a memory
    selection (the next ``decide`` selects), so the policy can encode the frames that arrived."""
    policy.prepare([_context(state, agent, MemorySelection([])) for state, agent in zip(states, agent_states)])


def _context(state: SlotState, agent: AgentState, selection: MemorySelection,
             expert_action: Action | None = None) -> PolicyContext:
    """What the policy sees of ``state`` at ``agent``: the selected and the recent frames, the
    executed actions and the frames the loop still holds."""
    return PolicyContext(
        episode=state.episode,
        t=state.t,
        state=agent.copy(),
        memory=[state.history[j] for j in selection.indices],
        recent=state.history.recent(RECENT_FRAMES),
        actions=tuple(state.actions),
        memory_token_mask=selection.token_mask,
        info=state.info,
        expert_action=expert_action,
        held_frames=None if state.keep_all_frames else state.history.held(),
    )


def _select(state: SlotState) -> MemorySelection:
    """The memory's selection for ``state``, timed, with the state's peak memory updated."""
    if state.memory is None:
        state.memory_bytes = max(state.memory_bytes, state.history.nbytes)
        return MemorySelection([])
    start = time.perf_counter()
    selection = state.memory.select()
    state.select_s += time.perf_counter() - start
    state.memory_bytes = max(state.memory_bytes, int(state.memory.nbytes) + state.history.nbytes)
    return selection


def _decide(states: list[SlotState], sims: list[Simulator], policy: Policy, expert: Expert | None,
            action_steps: int | None = None) -> None:
    expert_actions: list[Action | None] = [None] * len(states)
    if policy.needs_expert:
        if expert is None:
            raise ValueError(f"policy {type(policy).__name__} needs an expert; pass expert=")
        for i, (state, sim) in enumerate(zip(states, sims)):
            expert_actions[i] = expert.next_action(sim, sim.agent_state, state.episode)
            state.label = int(expert_actions[i])
    chunks = decide(states, [sim.agent_state for sim in sims], policy, expert_actions)
    for state, chunk in zip(states, chunks):
        state.pending.extend(chunk.actions if action_steps is None else chunk.actions[:action_steps])


def score_episode(episode: Episode, trajectory: np.ndarray, sim: Simulator, stopped: bool,
                  steps: int) -> dict[str, float]:
    """VLN-CE metrics of ``trajectory`` (``[T, 2]``) against the episode's dense expert locations
    (``info["gt_locations"]``, else its reference path), geodesics from ``sim``, and the length of
    the episode's reference path (``reference_length``, m: the x axis of SR against path length)."""
    reference = np.array([position_to_xy(p) for p in episode.info.get("gt_locations") or episode.reference_path])
    polyline = np.array([position_to_xy(p) for p in episode.reference_path]).reshape(-1, 2)
    goal = position_to_xy(episode.goal_position)
    metrics = episode_metrics(
        np.asarray(trajectory, dtype=np.float64),
        reference,
        lambda xy: sim.geodesic_distance(xy, goal),
        stopped=stopped,
        success_distance=episode.goals[0].radius,
        steps=steps,
        goal=goal,
    )
    return {**metrics, "reference_length": path_length(polyline)}


def _result(state: SlotState, sim: Simulator, keep_frames: bool) -> EpisodeResult:
    trajectory = np.stack(state.trajectory)
    return EpisodeResult(
        episode_id=state.episode.episode_id,
        metrics=score_episode(state.episode, trajectory, sim, state.stopped, len(state.actions)),
        trajectory=trajectory,
        actions=state.actions,
        decisions=state.decisions,
        parse_failures=state.parse_failures,
        aborted=state.aborted,
        frames=[r.rgb for r in state.history.all()] if keep_frames else None,
        ended_by="abort" if state.aborted else "stop" if state.stopped else "limit",
        memory_bytes=state.memory_bytes,
        select_s=state.select_s,
    )
