"""The server's half of the one loop: per robot session, the core's episode state and steps.

``PolicyEngine`` owns the policy, the memory factory and the encoder (the same plugins and the same
``decovln.core.rollout`` steps that evaluation runs): ``open`` starts a session's episode (memory
reset with the instruction), ``observe`` encodes and remembers streamed frames as they arrive,
``decide`` selects the memory and asks the policy for one chunk at the robot's reported pose.
Reference policies that need the expert (``policy=expert``) get it from a server-side simulator
holding the episode's scene; the same simulator checks a robot's streamed episode as the dataset
checks episode files (``decovln.core.episode_io.check_episode``). Every method, ``held_bytes``
included, runs on the server's single compute thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from decovln.core.actions import Action, ActionChunk
from decovln.core.episode_io import check_episode
from decovln.core.interfaces import Encoder, Expert, MemoryStrategy, Policy, Simulator
from decovln.core.rollout import SlotState, begin, decide, observe, prepare
from decovln.core.types import AgentState, Episode, Goal, Instruction


@dataclass
class StreamedFrame:
    """A decoded ``frame`` message."""

    seq: int
    t: float
    rgb: np.ndarray
    odometry: tuple[float, float, float] | None
    collided: bool


@dataclass
class Decision:
    chunk: ActionChunk
    frame_seq: int
    timings: dict[str, float]


class PolicyEngine:
    def __init__(self, policy: Policy, make_memory: Callable[[], MemoryStrategy] | None,
                 encoder: Encoder | None = None, expert: Expert | None = None,
                 make_simulator: Callable[[], Simulator] | None = None) -> None:
        if policy.needs_expert and (expert is None or make_simulator is None):
            raise ValueError(f"policy {type(policy).__name__} needs an expert and a simulator holding the scene "
                             "(the server builds them from the expert and simulator config groups)")
        self.policy, self.make_memory, self.encoder, self.expert = policy, make_memory, encoder, expert
        self._make_simulator = make_simulator
        self._simulator: Simulator | None = None
        self.policy.reset(1)

    @property
    def needs_episode(self) -> bool:
        """Whether a session must send its VLN-CE episode (the expert reads the scene and the path)."""
        return self.policy.needs_expert

    def episode(self, session_id: str, instruction: str, data: dict[str, Any] | None,
                source: str = "hello.episode") -> Episode:
        """The session's episode (``session_episode``); a streamed VLN-CE episode passes the dataset's
        checks first when the engine has a simulator (``EpisodeError`` naming ``source``)."""
        episode = session_episode(session_id, instruction, data, source)
        if data is not None and self._make_simulator is not None:
            check_episode(self._sim(), replace(episode, episode_id=str(data["episode_id"])), source)
        return episode

    def open(self, episode: Episode) -> SlotState:
        memory = self.make_memory() if self.make_memory is not None else None
        return begin(episode, memory, self.encoder)

    def observe(self, state: SlotState, frames: list[StreamedFrame]) -> None:
        """Every frame in arrival order (encoded in one batch); the newest sets the context's info."""
        if not frames:
            return
        observations = [{"rgb": f.rgb, "pose": f.odometry or (0.0, 0.0, 0.0)} for f in frames]
        observe([state] * len(frames), observations, self.encoder)
        state.info = {"collided": frames[-1].collided, "frame_seq": frames[-1].seq,
                      "odometry": frames[-1].odometry}

    def prepare(self, state: SlotState) -> None:
        """Between acts: let the policy encode the frames observed so far (``Policy.prepare``)."""
        if state.history:
            prepare([state], [self._agent(state)], self.policy)

    def decide(self, state: SlotState) -> Decision:
        """One chunk from the frames observed so far, at the newest frame's odometry."""
        if not state.history:
            raise LookupError("no frame observed yet: send a 'frame' before 'act'")
        odometry = state.info.get("odometry")
        agent = self._agent(state)
        expert_action: Action | None = None
        timings: dict[str, float] = {}
        if self.policy.needs_expert:
            if odometry is None:
                raise LookupError(f"policy {type(self.policy).__name__} needs the robot's pose: send 'odometry' with frames")
            start = time.perf_counter()
            simulator = self._scene(state.episode.scene_id)
            expert_action = self.expert.next_action(simulator, agent, state.episode)
            expert_s = time.perf_counter() - start
        chunk = decide([state], [agent], self.policy, [expert_action], timings)[0]
        if self.policy.needs_expert:
            timings["generate_s"] += expert_s  # the reference policy's answer is the expert's
        state.actions.extend(int(a) for a in chunk.actions)
        return Decision(chunk, int(state.info["frame_seq"]), timings)

    @staticmethod
    def _agent(state: SlotState) -> AgentState:
        """The agent at the newest frame's odometry (the origin without one)."""
        odometry = state.info.get("odometry")
        return AgentState(np.array(odometry[:2] if odometry else (0.0, 0.0)), float(odometry[2] if odometry else 0.0))

    def held_bytes(self, state: SlotState | None) -> int:
        """What an episode holds between its steps: the frames the loop keeps, the memory strategy's
        state and the policy's caches for it (``Policy.episode_nbytes``)."""
        if state is None:
            return 0
        memory = state.memory.nbytes if state.memory is not None else 0
        return state.history.nbytes + memory + self.policy.episode_nbytes(state.episode.episode_id)

    def close(self, state: SlotState) -> None:
        """Free what the session held: the policy's per-episode cache, the memory and the frames."""
        self.policy.end_episode(state.episode.episode_id)
        state.history.release()
        state.memory = None

    def _scene(self, scene_id: str) -> Simulator:
        self._sim().load_scene(scene_id)
        return self._sim()

    def _sim(self) -> Simulator:
        if self._simulator is None:
            self._simulator = self._make_simulator()
        return self._simulator

    def shutdown(self) -> None:
        if self._simulator is not None:
            self._simulator.close()
            self._simulator = None


def session_episode(session_id: str, instruction: str, episode: dict[str, Any] | None,
                    source: str = "hello.episode") -> Episode:
    """The session's episode: the robot's VLN-CE episode (its instruction replaced by the one sent),
    or a bare episode around the instruction (a real robot has no scene); its id is unique per session,
    so policies that cache per episode never mix two robots."""
    if episode is None:
        return Episode(f"{session_id}/robot", 0, "", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [Goal([0.0, 0.0, 0.0])],
                       [[0.0, 0.0, 0.0]], Instruction(instruction))
    parsed = Episode.from_dict(episode, source=source)
    parsed.episode_id = f"{session_id}/{parsed.episode_id}"
    parsed.instruction.instruction_text = instruction
    return parsed
