"""The robot: a simulator driven in continuous time, streaming its camera to the policy server.

Simulated time advances by one control tick (``1 / control_hz`` s) per iteration, paced to the wall
clock (``time_scale`` simulated seconds per wall second), so network and model latency act on the
motion as on a real base. Each tick: replies are read (a chunk becomes the controller's target,
composed on the pose of the newest frame the decision saw), the next chunk is asked for once the
current one's remaining share drops to ``request_at`` (0: stop-and-go, ask only at rest), the
watchdog brakes the base when no chunk came for ``watchdog_s``, the controller's command moves the
base (``Simulator.move_continuous``) and, at ``camera_hz``, the frame taken there is queued for
sending. A base that makes no progress for ``controller.stall_s`` (blocked) gives up its target and
the rest of its chunk, and asks for a new one: the next frames report the collision. Nothing in the
loop waits for the network: it only queues and polls (``Link``). A link alone for its
``reconnect_timeout_s`` (``ServerLost``) ends the episode: the base brakes to rest and the episode
is recorded as ``server_lost``, and no further episode starts.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from decovln.core.actions import Action
from decovln.core.interfaces import Simulator
from decovln.core.rollout import score_episode
from decovln.core.types import Episode
from decovln.serve import protocol
from decovln.serve.client import Link, LinkOptions, ServerLost
from decovln.serve.controller import EXECUTIONS, Limits, Pose, UnicycleController, compose, moves_before_stop, plan
from decovln.serve.netem import DelayProxy

TIMING_KEYS = ("queue_s", "encode_s", "select_s", "generate_s")
OUTCOMES = ("stop", "time_limit", "server_lost")  # how an episode ended: STOP, robot.max_time_s, the server gone
POSE_LOG = 512  # frames whose pose is remembered (a chunk is composed on the pose of the frame it saw)


@dataclass(frozen=True)
class RobotOptions:
    """The robot side of ``conf/robot/default.yaml`` (episodes and transport are read by the stage)."""

    camera_hz: float = 10.0
    control_hz: float = 20.0
    request_at: float = 0.5
    request_lead: float = 1.5
    execution: str = "pose"
    watchdog_s: float = 1.0
    max_time_s: float = 120.0
    time_scale: float = 1.0
    image_format: str = "jpeg"
    jpeg_quality: int = 90
    controller: Limits = field(default_factory=Limits)

    def __post_init__(self) -> None:
        if self.execution not in EXECUTIONS:
            raise ValueError(f"robot.execution={self.execution!r}; valid: {', '.join(EXECUTIONS)}")
        if not 0.0 <= self.request_at < 1.0:
            raise ValueError(f"robot.request_at={self.request_at} must be in [0, 1) (0: stop-and-go)")
        if not self.request_lead >= 0.0:
            raise ValueError(f"robot.request_lead={self.request_lead} must be >= 0 (0: request_at alone)")
        if self.image_format not in protocol.IMAGE_FORMATS:
            raise ValueError(f"robot.image_format={self.image_format!r}; valid: {', '.join(protocol.IMAGE_FORMATS)}")
        if not 1 <= self.jpeg_quality <= 95:
            raise ValueError(f"robot.jpeg_quality={self.jpeg_quality} must be in 1..95")
        for name in ("camera_hz", "control_hz", "watchdog_s", "max_time_s", "time_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"robot.{name}={getattr(self, name)} must be > 0")
        if self.camera_hz > self.control_hz:
            raise ValueError(f"robot.camera_hz={self.camera_hz} must be <= robot.control_hz={self.control_hz}")

    @classmethod
    def from_config(cls, node: Mapping[str, Any], **overrides: Any) -> "RobotOptions":
        values = {k: v for k, v in {**dict(node), **overrides}.items() if k in {f.name for f in fields(cls)}}
        if "controller" in values and not isinstance(values["controller"], Limits):
            values["controller"] = Limits(**dict(values["controller"]))
        return cls(**values)


@dataclass
class RobotEpisode:
    """One episode as the robot lived it (times in simulated seconds unless named ``wall``)."""

    episode_id: str
    metrics: dict[str, float]
    trajectory: np.ndarray
    stopped: bool
    duration_s: float
    wall_s: float
    started_at: float  # epoch seconds when the episode began (the decisions' ``at`` are on the same clock)
    waiting_s: float
    first_chunk_s: float  # simulated time until the first chunk arrived (connect, hello, first decision); nan: none came
    decisions: list[dict[str, float]]  # per chunk: latency parts (s) and ``at``, when it came (epoch s)
    frames_taken: int
    frames_sent: int
    frame_bytes: int
    frames_dropped: int  # taken but never observed: outbox overflow, offline, lost queued, the server's queue
    watchdog_stops: int
    reconnects: int
    new_sessions: int
    stalls: int
    actions: int
    outcome: str = "stop"  # one of OUTCOMES
    lost: str = ""  # server_lost: what the link said (the server, how long, the last attempt)
    served_by: str = ""  # the server's policy and memory, from its welcome ("expert + recent")

    @property
    def server_lost(self) -> bool:
        return self.outcome == "server_lost"

    @property
    def waiting_ratio(self) -> float:
        return self.waiting_s / max(self.duration_s, 1e-9)

    @property
    def waiting_after_first_s(self) -> float:
        """Waiting once the first chunk came: the stalls of streaming itself, without the start-up
        (at least 0: ``waiting_s`` sums the ticks that ``first_chunk_s`` counts, rounding otherwise)."""
        return max(0.0, self.waiting_s - self.first_chunk_s) if self.decisions else 0.0

    def record(self) -> dict[str, Any]:
        """The per-episode JSONL record (besides ``episode_id``)."""
        return {**self.metrics, "outcome": self.outcome, "lost": self.lost, "served_by": self.served_by,
                "stopped": self.stopped, "duration_s": self.duration_s, "wall_s": self.wall_s,
                "waiting_ratio": self.waiting_ratio, "first_chunk_s": self.first_chunk_s, "decisions": len(self.decisions),
                "frames_taken": self.frames_taken, "frames_sent": self.frames_sent,
                "bytes_per_frame": self.frame_bytes / max(1, self.frames_sent),
                "frames_dropped": self.frames_dropped, "watchdog_stops": self.watchdog_stops,
                "reconnects": self.reconnects, "new_sessions": self.new_sessions, "stalls": self.stalls}


def camera_of(obs: dict[str, Any], hfov: float) -> protocol.Camera:
    height, width = obs["rgb"].shape[:2]
    return protocol.Camera(int(width), int(height), float(hfov))


async def drive(sim: Simulator, episode: Episode, link_options: LinkOptions, options: RobotOptions,
                hfov: float = 90.0, forward_step: float = 0.25, turn_angle: float = 15.0,
                instruction: str | None = None) -> RobotEpisode:
    """Run one episode against the server at ``link_options.url``; returns what happened."""
    obs, _ = sim.reset(options={"episode": episode})
    text = instruction if instruction is not None else episode.instruction.instruction_text
    link = Link(link_options, protocol.hello(text, camera_of(obs, hfov), episode=episode.to_dict()))
    link.start()
    try:
        result = await _Episode(sim, episode, link, options, forward_step, turn_angle).run(obs)
        welcome = link.welcome
        return replace(result, served_by=f"{welcome.get('policy', '?')} + {welcome.get('memory', '?')}" if welcome else "")
    finally:
        await link.close()


class _Episode:
    def __init__(self, sim: Simulator, episode: Episode, link: Link, options: RobotOptions,
                 forward_step: float, turn_angle: float) -> None:
        self.sim, self.episode, self.link, self.options = sim, episode, link, options
        self.forward_step, self.turn_angle = forward_step, turn_angle
        self.controller = UnicycleController(options.controller)
        self.targets: list[Pose] = []      # actions mode: the chunk's remaining per-action relative poses
        self.ending = False                # the active chunk ends with STOP
        self.outstanding: tuple[int, float] | None = None  # (req, simulated time asked)
        self.waiting_since: float | None = 0.0
        self.poses: OrderedDict[int, Pose] = OrderedDict()
        self.decisions: list[dict[str, float]] = []
        self.req = self.seq = self.watchdog_stops = self.actions = 0
        self.halted = False
        self.server_dropped = 0  # the current session's count (its chunks say it)
        self.earlier_dropped = 0  # those of the sessions before it in this episode (the server restarted)
        self.lost = ""  # set when the link gave up on the server: the base brakes to rest, and the episode ends
        self.rtt_s = 0.0  # the round trips' running mean (wall seconds): how early to ask

    def pose(self) -> Pose:
        state = self.sim.agent_state
        return float(state.position[0]), float(state.position[1]), float(state.heading)

    async def run(self, obs: dict[str, Any]) -> RobotEpisode:
        opts = self.options
        dt = 1.0 / opts.control_hz
        camera_every = max(1, round(opts.control_hz / opts.camera_hz))
        loop = asyncio.get_running_loop()
        wall_start, started_at, tick, t, waiting = loop.time(), time.time(), 0, 0.0, 0.0
        first_chunk = math.nan  # the base stands still until then: all of it is waiting
        trajectory = [self.sim.agent_state.position.copy()]
        collided = False
        self._send_frame(obs, t, collided)
        while True:
            self._read_replies(t)
            if self.decisions and math.isnan(first_chunk):
                first_chunk = t
            if not self.lost:
                self._maybe_request(t)
                self._watchdog(t)
            if self.controller.target is None and self.targets and not self.controller.moving:
                self.controller.set_target(compose(self.pose(), self.targets.pop(0)), self.pose())
            stalls = self.controller.stalled
            v, w = self.controller.update(self.pose(), dt)
            if self.controller.stalled > stalls:
                self.targets = []  # blocked: the rest of the chunk assumed this move; ask for a new chunk
            camera = (tick + 1) % camera_every == 0
            obs, info = self.sim.move_continuous(v * dt, w * dt, observe=camera)
            collided = collided or bool(info.get("collided"))
            tick += 1
            t = tick * dt
            trajectory.append(self.sim.agent_state.position.copy())
            idle = self.controller.target is None and not self.targets and not self.controller.moving
            if idle and not self.ending:
                waiting += dt
            if camera:
                self._send_frame(obs, t, collided)
                collided = False
            if (idle and self.ending) or t >= opts.max_time_s or (self.lost and not self.controller.moving):
                break
            await asyncio.sleep(max(0.0, wall_start + tick * dt / opts.time_scale - loop.time()))
        dense = np.array(trajectory)
        metrics = score_episode(self.episode, resample(dense, self.forward_step), self.sim, self.ending, self.actions)
        outcome = "server_lost" if self.lost else "stop" if self.ending else "time_limit"
        if outcome == "time_limit" and self.link.alone_s() > 0:  # the episode's end came while the server was gone
            outcome, self.lost = "server_lost", (f"the episode reached robot.max_time_s={opts.max_time_s:g} s while "
                                                 f"the server {self.link.options.url} was gone ({self.link.problem})")
        return RobotEpisode(
            episode_id=self.episode.episode_id, metrics=metrics, trajectory=dense, stopped=self.ending,
            duration_s=t, wall_s=loop.time() - wall_start, started_at=started_at, waiting_s=waiting, first_chunk_s=first_chunk, decisions=self.decisions,
            frames_taken=self.seq, frames_sent=self.link.frames_sent, frame_bytes=self.link.frame_bytes,
            frames_dropped=self.link.frames_dropped + self.link.frames_offline + self.earlier_dropped + self.server_dropped,
            watchdog_stops=self.watchdog_stops, reconnects=max(0, self.link.connects - 1),
            new_sessions=max(0, self.link.new_sessions - 1), stalls=self.controller.stalled, actions=self.actions,
            outcome=outcome, lost=self.lost)

    # ------------------------------------------------------------------ tick parts
    def _send_frame(self, obs: dict[str, Any], t: float, collided: bool) -> None:
        pose = self.pose()
        self.poses[self.seq] = pose
        if len(self.poses) > POSE_LOG:
            self.poses.popitem(last=False)
        image = protocol.encode_image(obs["rgb"], self.options.image_format, self.options.jpeg_quality)
        self.link.send_frame(protocol.frame(self.seq, t, image, pose, collided))
        self.seq += 1

    def _read_replies(self, t: float) -> None:
        if self.lost:
            return
        try:
            events = self.link.poll()
        except ServerLost as lost:  # alone too long: brake to rest and end the episode
            self.lost, self.outstanding, self.targets, self.ending = str(lost), None, [], False
            self.controller.clear()
            return
        for event in events:
            if event.kind == "connected" and not event.message.get("resumed"):
                self.earlier_dropped += self.server_dropped  # a new session counts its drops from 0
                self.server_dropped = 0
            elif event.kind == "chunk" and self.outstanding and event.message["req"] == self.outstanding[0]:
                self._start_chunk(event.message, event.rtt_s, t)
            elif event.kind == "lost" or (event.kind == "error" and self.outstanding
                                          and event.message.get("req") == self.outstanding[0]):
                self.outstanding = None  # unanswered: ask again
                self.waiting_since = t if self.waiting_since is None else self.waiting_since

    def _start_chunk(self, message: dict[str, Any], rtt: float, t: float) -> None:
        self.outstanding, self.waiting_since, self.halted = None, None, False
        timings = message["timings"]
        server = float(timings["server_s"])
        self.rtt_s = rtt if not self.decisions else 0.7 * self.rtt_s + 0.3 * rtt
        self.decisions.append({"rtt_s": rtt, "network_s": max(0.0, rtt - server), "server_s": server,
                               **{k: float(timings.get(k, 0.0)) for k in TIMING_KEYS}, "at": time.time()})
        self.server_dropped = int(message.get("frames_dropped", 0))
        actions = [int(a) for a in message["actions"]]
        moves = plan(actions, self.options.execution, self.forward_step, self.turn_angle)
        self.actions += len(moves_before_stop(actions))
        self.ending = Action.STOP in actions
        base = self.poses.get(int(message["frame_seq"]), self.pose())
        self.controller.clear()
        if self.options.execution == "pose":
            self.targets = []
            if moves:
                self.controller.set_target(compose(base, moves[0]), self.pose())
        else:
            self.targets = moves  # each from the pose the previous one reached

    def _maybe_request(self, t: float) -> None:
        if self.ending or self.outstanding is not None or not self.link.accepting:
            return
        used_up = self.controller.target is None and not self.targets
        # streaming: ask when request_at of the last target is left, or sooner when less time is left
        # than request_lead round trips take (simulated seconds), so that a short chunk does not stall,
        # or when the base has come no closer for that long (blocked: the chunk will not be finished)
        lead_s = self.options.request_lead * self.rtt_s * self.options.time_scale
        c, pose = self.controller, self.pose()
        early = (self.options.request_at > 0 and c.target is not None and not self.targets
                 and (c.remaining(pose) <= self.options.request_at or c.time_to_go(pose) <= lead_s
                      or 0 < lead_s <= c.since_progress))
        if (used_up and not self.controller.moving) or early:
            self.req += 1
            if self.link.request(self.req):
                self.outstanding = (self.req, t)
                self.waiting_since = t if self.waiting_since is None else self.waiting_since

    def _watchdog(self, t: float) -> None:
        """No chunk within ``watchdog_s`` of asking (or of losing the server): brake to rest."""
        if self.waiting_since is None or self.halted or self.ending:
            return
        if t - self.waiting_since > self.options.watchdog_s:
            self.halted = True
            if self.controller.target is not None or self.targets or self.controller.moving:
                self.watchdog_stops += 1
            self.controller.clear()
            self.targets = []


def resample(trajectory: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along a dense trajectory (and its end), so that metrics read a
    continuous run as they read one position per discrete step."""
    points = np.asarray(trajectory, dtype=np.float64)
    keep = [points[0]]
    for p in points[1:]:
        if np.linalg.norm(p - keep[-1]) >= spacing:
            keep.append(p)
    if np.linalg.norm(points[-1] - keep[-1]) > 1e-9:
        keep.append(points[-1])
    return np.array(keep)


async def run_robot(sim: Simulator, episodes: Sequence[Episode], link_options: LinkOptions, options: RobotOptions,
                    delay_s: float = 0.0, jitter_s: float = 0.0, hfov: float = 90.0, forward_step: float = 0.25,
                    turn_angle: float = 15.0, instruction: str | None = None,
                    on_result: Callable[[RobotEpisode], None] | None = None) -> list[RobotEpisode]:
    """Every episode in turn, through a ``DelayProxy`` when ``delay_s`` or ``jitter_s`` is set; an
    episode that lost its server is the last."""
    proxy = None
    if delay_s or jitter_s:
        parsed = urlsplit(link_options.url)
        proxy = DelayProxy(parsed.hostname, parsed.port, delay_s, jitter_s)
        port = await proxy.start()
        link_options = replace(link_options, url=f"ws://127.0.0.1:{port}{parsed.path}")
    results = []
    try:
        for episode in episodes:
            result = await drive(sim, episode, link_options, options, hfov, forward_step, turn_angle, instruction)
            results.append(result)
            if on_result is not None:
                on_result(result)
            if result.server_lost:  # no server to run the next one on
                break
    finally:
        if proxy is not None:
            await proxy.stop()
    return results
