"""Soak and load: robots streaming at 10 frames/s against one policy server for minutes, alone and
beside a hostile client that floods hello-less connections (issue 62).

    python benchmarks/soak_serve.py [--minutes 10] [--robots 4] [--flood 16] [--conditions alone,flood]
                                    [--scale small] [--runs DIR] [--server OVERRIDE ...]

Per condition, ``python -m decovln task=serve`` runs in a subprocess (by default a default server at
``scale=small``: the small ``vlm`` from the packaged base ``vlm_small_contrast_05``, AMR memory, the
``tiny_clip`` encoder, built into ``--runs`` on first use; ``--server`` replaces these overrides).
``--robots`` robots run in a process each (as each is its own machine), on its own houses
simulator, in real time with the ``robot`` group's defaults (camera at 10 Hz, streaming), driving ``val_unseen`` episodes one after
another (robot ``i`` takes episodes ``i``, ``i + robots``, ...) until ``--minutes`` have passed (the
last episode of each is cut at that time). With ``flood``, ``decovln.serve.flood.Flood`` holds
``--flood`` connections that never say hello, each reopened as soon as the server closes it, from
before the robots start to their end.

Printed per minute: decisions, act latency p50 / p99 (the robots' round trips, ask to chunk; beside
it the server's part: from the act's arrival to its reply), the server's RSS (the minute's largest sample; sampled every 2 s) and the episodes that ended. Per
condition: RSS at rest, RSS drift after the first minute (the largest sample after it minus the
last sample of minute 1) and the range of the samples of the run's second half, p99 / p50 over the
whole run, sessions dropped (evicted or closed idle by the server; a robot's session or server gone
mid-episode: a new session, or ``server_lost``), connections lost and resumed, frames dropped of
frames taken, the longest
wait for a first chunk, SR of the episodes that ended by themselves, and the server's and the
flood's counts. Goals (issue 62): drift <= 50 MB, p99 <= 2x p50, no session dropped, alone and
flooded alike; they are printed, never asserted.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections import Counter
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from PIL import Image
from websockets.sync.client import connect

from decovln.core.atomic import atomic_write_json
from decovln.core.interfaces import SIMULATORS
from decovln.core.progress import print_table
from decovln.pipeline.config import register_configs, resolved_dict
from decovln.pipeline.graph.episodes import for_split
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.serve import protocol
from decovln.serve.client import LinkOptions
from decovln.serve.flood import Flood
from decovln.serve.robot import RobotEpisode, RobotOptions, drive

REPO = Path(__file__).resolve().parent.parent
FILL_SERVER = ["policy=forward", "memory=uniform", "serve.encode_frames=false"]  # keeps every frame, computes little
DEFAULT_SERVER = ["policy=vlm", "memory=amr", f"serve.checkpoint={REPO / 'decovln/bases/vlm_small_contrast_05'}"]
SAMPLE_EVERY_S = 2.0
ROBOT_START_S = 20.0  # the robots' processes start this long after they are launched (all at once)
MIN_EPISODE_S = 30.0  # a robot starts no episode with less time left (a crowded server takes seconds to welcome it)
MB = 1e6


def compose_config(overrides: Sequence[str]):
    register_configs()
    with initialize_config_dir(config_dir=str(REPO / "decovln" / "conf"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


@contextlib.contextmanager
def server_process(overrides: Sequence[str], log: Path) -> Iterator[tuple[subprocess.Popen, int]]:
    """``task=serve`` with ``overrides`` in a subprocess, once its ``/health`` answers; SIGTERM at the end."""
    port = free_port()
    command = [sys.executable, "-m", "decovln", "task=serve", "logger=none", *overrides, f"serve.port={port}"]
    with log.open("wb") as sink:
        server = subprocess.Popen(command, cwd=REPO, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 900  # the first run builds the encoder and the episodes
        while True:
            with contextlib.suppress(OSError):
                health(port)
                break
            if server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"task=serve did not come up; its log: {log}\n{log.read_text()[-3000:]}")
            time.sleep(1.0)
        yield server, port
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()


def health(port: int) -> dict:
    return json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=5).read())


@dataclass
class Sampler:
    """The server's RSS every ``SAMPLE_EVERY_S`` (epoch seconds, bytes), in a background thread."""

    pid: int
    samples: list[tuple[float, int]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def __enter__(self) -> "Sampler":
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time(), rss_bytes(self.pid)))
            self._stop.wait(SAMPLE_EVERY_S)


def robot_process(index: int, robots: int, overrides: Sequence[str], url: str, start: float,
                  until: float) -> list[RobotEpisode]:
    """(a process of its own, as a robot is its own machine) From the epoch time ``start``, episodes
    ``index``, ``index + robots``, ... (cycling) until ``until``, the last cut there."""
    cfg = compose_config(overrides)
    episodes = for_split(cfg, RunContext(Path(cfg.paths.runs) / "soak", Path(cfg.paths.cache), NoLogger()), "val_unseen")
    options = RobotOptions.from_config(cfg.robot)
    link = LinkOptions(url, max_outbox_frames=int(cfg.robot.max_outbox_frames),
                       backoff_initial_s=float(cfg.robot.backoff_initial_s), backoff_max_s=float(cfg.robot.backoff_max_s),
                       reconnect_timeout_s=float(cfg.robot.reconnect_timeout_s))
    sim = SIMULATORS.build(resolved_dict(cfg.simulator))
    results, n = [], index
    time.sleep(max(0.0, start - time.time()))
    try:
        while (left := until - time.time()) > MIN_EPISODE_S:
            episode = episodes[n % len(episodes)]
            results.append(asyncio.run(drive(sim, episode, link, replace(options, max_time_s=min(options.max_time_s, left)),
                                             float(cfg.simulator.hfov), sim.forward_step, sim.turn_angle)))
            n += robots
    finally:
        sim.close()
    return results


def percentile_ms(values: Sequence[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if len(values) else float("nan")


def run_condition(name: str, flood: int, args: argparse.Namespace, robot_overrides: Sequence[str],
                  server: Sequence[str]) -> dict:
    """One condition end to end; returns its figures (and prints a line per minute as it goes)."""
    log = Path(args.runs) / f"soak_{name}_server.log"
    with server_process(server, log) as (process, port), Sampler(process.pid) as sampler, \
            contextlib.ExitStack() as stack, ProcessPoolExecutor(args.robots, get_context("spawn")) as pool:
        url = f"ws://127.0.0.1:{port}"
        time.sleep(3 * SAMPLE_EVERY_S)
        rest = sampler.samples[-1][1]
        flooding = stack.enter_context(Flood(url, flood)) if flood else None
        if flooding is not None:
            deadline = time.monotonic() + 30
            while health(port)["pending"] < flood and time.monotonic() < deadline:
                time.sleep(0.2)
        start = time.time() + ROBOT_START_S  # the robots' processes start (imports, scenes) in the meantime
        until = start + 60 * args.minutes
        robots = [pool.submit(robot_process, i, args.robots, robot_overrides, url, start, until) for i in range(args.robots)]
        time.sleep(max(0.0, start - time.time()))
        report_minutes(name, start, args.minutes, port, sampler)
        results = [result for robot in robots for result in robot.result()]
        counts = health(port)["counts"]
        flood_counts = dict(flooding.counts) if flooding is not None else {}
    return figures(name, start, args.minutes, results, sampler.samples, rest, counts, flood_counts)


def fill_client(port: int, side: int, jpeg: bytes, batch: int = 16) -> tuple[int, Counter]:
    """A client that streams ``side`` x ``side`` frames, an ``act`` after every ``batch``, until the server
    refuses a frame (``over_budget``): its frames sent and the server's error codes."""
    errors: Counter = Counter()
    seq = 0
    with connect(f"ws://127.0.0.1:{port}", proxy=None, compression=None, max_size=None) as ws:
        ws.send(protocol.pack(protocol.hello("walk to the kitchen", protocol.Camera(side, side, 90.0))))
        welcome = protocol.unpack(ws.recv(timeout=60), 1 << 24)
        if welcome["type"] != "welcome":
            errors[welcome.get("code", welcome["type"])] += 1
            return seq, errors
        while not errors["over_budget"]:
            for _ in range(batch):
                ws.send(protocol.pack(protocol.frame(seq, 0.1 * seq, {"format": "jpeg", "data": jpeg})))
                seq += 1
            ws.send(protocol.pack({"type": "act", "req": seq}))
            while (reply := protocol.unpack(ws.recv(timeout=600), 1 << 24))["type"] != "chunk":
                errors[reply["code"]] += 1
                if reply.get("req") == seq or reply.get("fatal"):
                    break
    return seq, errors


def run_fill(args: argparse.Namespace, server: Sequence[str]) -> list:
    """``--robots`` clients fill the server's byte budget at once; RSS at rest, when full and at the peak."""
    rng = np.random.default_rng(0)
    buffer = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (args.fill_side, args.fill_side, 3), dtype=np.uint8)).save(
        buffer, format="JPEG", quality=90)
    with server_process(server, Path(args.runs) / "soak_fill_server.log") as (process, port), \
            Sampler(process.pid) as sampler, ThreadPoolExecutor(args.robots) as pool:
        time.sleep(3 * SAMPLE_EVERY_S)
        rest, start = sampler.samples[-1][1], time.time()
        clients = [pool.submit(fill_client, port, args.fill_side, buffer.getvalue()) for _ in range(args.robots)]
        sent = [c.result() for c in clients]
        held, seconds = health(port)["bytes"], time.time() - start
        time.sleep(2 * SAMPLE_EVERY_S)
        full = sampler.samples[-1][1]
        peak = max(rss for at, rss in sampler.samples if at >= start)
    errors = sum((e for _, e in sent), Counter())
    return [f"{args.robots} clients, {args.fill_side} px frames", f"{rest / MB:.0f}", f"{held / MB:.0f}",
            f"{full / MB:.0f}", f"{peak / MB:.0f}", f"{(full - rest) / MB:+.0f}", sum(n for n, _ in sent),
            ", ".join(f"{code} {n}" for code, n in sorted(errors.items())) or "-", f"{seconds:.0f}"]


def decisions_by_minute(start: float, minutes: int, results: Sequence[RobotEpisode]) -> list[list[dict]]:
    """The decisions (round trip, server time, ...) that came in each minute since ``start``."""
    buckets: list[list[dict]] = [[] for _ in range(minutes)]
    for result in results:
        for d in result.decisions:
            minute = int((d["at"] - start) // 60)
            if 0 <= minute < minutes:
                buckets[minute].append(d)
    return buckets


def rss_by_minute(start: float, minutes: int, samples: Sequence[tuple[float, int]]) -> list[list[int]]:
    buckets: list[list[int]] = [[] for _ in range(minutes)]
    for at, rss in samples:
        minute = int((at - start) // 60)
        if 0 <= minute < minutes:
            buckets[minute].append(rss)
    return buckets


def report_minutes(name: str, start: float, minutes: int, port: int, sampler: Sampler) -> None:
    """A progress line as each minute ends: the server's RSS, sessions and counts."""
    for minute in range(1, minutes + 1):
        time.sleep(max(0.0, start + 60 * minute - time.time()))
        rss = rss_by_minute(start, minutes, list(sampler.samples))[minute - 1]
        state = health(port)
        print(f"{name}: minute {minute} of {minutes}, server RSS {max(rss, default=0) / MB:.0f} MB, "
              f"{state['sessions']} sessions, {state['pending']} pending, {state['counts']}", flush=True)


def figures(name: str, start: float, minutes: int, results: Sequence[RobotEpisode],
            samples: Sequence[tuple[float, int]], rest: int, counts: dict, flood_counts: dict) -> dict:
    decisions = decisions_by_minute(start, minutes, results)
    rss = rss_by_minute(start, minutes, samples)
    ended = [int((r.started_at + r.wall_s - start) // 60) for r in results]
    rows = []
    for m, bucket in enumerate(decisions):
        rtt, server = [d["rtt_s"] for d in bucket], [d["server_s"] for d in bucket]
        rows.append([f"{name}, minute {m + 1}", len(bucket), f"{percentile_ms(rtt, 50):.1f} / {percentile_ms(rtt, 99):.1f}",
                     f"{percentile_ms(server, 50):.1f} / {percentile_ms(server, 99):.1f}",
                     f"{max(rss[m], default=0) / MB:.0f}", ended.count(m)])
    after_first = [v for bucket in rss[1:] for v in bucket]
    second_half = [v for bucket in rss[minutes // 2:] for v in bucket]
    all_rtt = [d["rtt_s"] for bucket in decisions for d in bucket]
    robot_lost = sum(r.new_sessions + r.server_lost for r in results)  # a session or its server gone mid-episode
    scored = [r for r in results if r.outcome == "stop"]
    return {
        "rows": rows,
        "summary": [
            name, f"{rest / MB:.0f}", f"{max(rss[0], default=0) / MB:.0f}",
            f"{(max(after_first) - rss[0][-1]) / MB:+.0f}" if after_first and rss[0] else "-",
            f"{min(second_half) / MB:.0f}-{max(second_half) / MB:.0f}" if second_half else "-",
            f"{percentile_ms(all_rtt, 50):.1f} / {percentile_ms(all_rtt, 99):.1f}",
            f"{percentile_ms(all_rtt, 99) / percentile_ms(all_rtt, 50):.2f}",
            f"{counts.get('sessions_evicted', 0) + counts.get('sessions_idle_closed', 0)} / {robot_lost}",
            str(sum(r.reconnects for r in results)),
            f"{sum(r.frames_dropped for r in results)} of {sum(r.frames_taken for r in results)}",
            f"{max((r.first_chunk_s for r in results if r.decisions), default=float('nan')):.2f}",
            f"{len(results)} ({len(scored)} stopped)",
            f"{np.mean([r.metrics['sr'] for r in scored]):.2f}" if scored else "-",
        ],
        "counts": counts, "flood": flood_counts, "rss": list(samples), "start": start,
        "decisions": [d for bucket in decisions for d in bucket],
        "episodes": [{"episode_id": r.episode_id, "started_at": r.started_at, **r.record()} for r in results],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=int, default=10)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--flood", type=int, default=16, help="hello-less connections of the flooded condition")
    parser.add_argument("--conditions", default="alone,flood",
                        help="alone, flood (robots), fill (clients that fill serve.max_bytes)")
    parser.add_argument("--fill-side", type=int, default=256, help="camera side of the fill clients, px")
    parser.add_argument("--scale", default="small")
    parser.add_argument("--runs", default=str(REPO / "runs" / "soak_serve"), help="paths.runs (cache and logs)")
    parser.add_argument("--server", nargs="*", default=DEFAULT_SERVER, help="task=serve overrides")
    parser.add_argument("--out", help="write every condition's figures, decisions and RSS samples to this JSON file")
    args = parser.parse_args()
    Path(args.runs).mkdir(parents=True, exist_ok=True)
    common = [f"scale={args.scale}", f"paths.runs={args.runs}"]
    robot_overrides = [*common, "logger=none"]
    cfg = compose_config(robot_overrides)
    episodes = for_split(cfg, RunContext(Path(args.runs) / "soak", Path(cfg.paths.cache), NoLogger()), "val_unseen")
    server = [*common, *args.server]
    conditions = args.conditions.split(",")
    if "fill" in conditions:
        fill = [*common, *(args.server if args.server is not DEFAULT_SERVER else FILL_SERVER)]
        print(f"fill: task=serve {' '.join(fill)}", flush=True)
        print_table("the byte budget filled", ["clients", "RSS at rest MB", "held MB (/health bytes)", "RSS full MB",
                                               "RSS peak MB", "growth MB", "frames sent", "errors", "seconds"],
                    [run_fill(args, fill)])
    if set(conditions) - {"fill"}:
        print(f"server: task=serve {' '.join(server)}; {args.robots} robots (a process each), {len(episodes)} "
              f"val_unseen episodes, {args.minutes} min per condition", flush=True)
    done = {name: run_condition(name, args.flood if name == "flood" else 0, args, robot_overrides, server)
            for name in conditions if name != "fill"}
    if not done:
        return
    print_table("per minute", ["condition, minute", "decisions", "act p50 / p99 ms", "of which server p50 / p99 ms",
                               "server RSS MB", "episodes ended"], [row for d in done.values() for row in d["rows"]])
    print_table(f"{args.robots} robots at 10 frames/s, {args.minutes} min", [
        "condition", "RSS at rest MB", "RSS minute 1 MB", "drift after minute 1 MB",
        "RSS second half MB", "act p50 / p99 ms", "p99 / p50", "sessions dropped (server / robots)",
        "connections lost (resumed)", "frames dropped", "longest first chunk s",
        "episodes", "SR (stopped)"], [d["summary"] for d in done.values()])
    for name, d in done.items():
        print(f"{name}: server counts {d['counts']}" + (f"; flood {d['flood']}" if d["flood"] else ""), flush=True)
    if args.out:
        atomic_write_json(args.out, done)


if __name__ == "__main__":
    main()
