"""The policy server's memory under a hostile client: a 4096 x 4096 camera, 30 JPEG frames of ~263 KB.

    python benchmarks/serve_memory_attack.py [--frames 30] [--side 4096] [--jpeg-kb 263]
                                             [--row LABEL=override,override ...] [--repo DIR]

Each row starts ``python -m decovln task=serve`` (smoke scale, the ``forward`` policy, ``uniform``
memory: the loop holds every frame of the episode, the worst case for the history) in a subprocess
with the row's ``serve.*`` overrides, waits for ``/health``, reads the server's RSS at rest, then one
client says ``hello`` with the big camera, sends the frames as fast as the socket takes them and asks
for a chunk once they are all in. The server's RSS is sampled every 10 ms until the reply and one
second after it. Printed per row: the configured byte budget (``serve.max_bytes``), RSS at rest,
peak RSS, growth (peak minus rest), the frames the session observed and dropped (the chunk's
counters), the error codes the server answered and how long the attack took.

``--repo DIR`` runs the server from another checkout (e.g. a ``git worktree`` of an older commit)
with the same client, so a before / after pair is measured on the same machine; rows without
overrides then run that checkout's defaults.
"""

from __future__ import annotations

import argparse
import collections
import io
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
from PIL import Image
from websockets.sync.client import connect

from decovln.core.progress import print_table
from decovln.serve import protocol

REPO = Path(__file__).resolve().parent.parent
SERVER = ["task=serve", "scale=smoke", "logger=none", "policy=forward", "memory=uniform", "serve.encode_frames=false"]
DEFAULT_ROWS = {
    "defaults (frames downscaled to serve.max_image_pixels)": [],
    "full-size frames (48 MiB each), 256 MiB budgets": [
        "serve.max_image_pixels=16777216", "serve.max_session_bytes=268435456", "serve.max_bytes=268435456"],
}
MIB = 1 << 20


def attack_jpeg(side: int, target_bytes: int) -> bytes:
    """A ``side`` x ``side`` JPEG of about ``target_bytes``: smooth colour fields with fine noise, the
    JPEG quality searched so that the file comes closest to the target."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:side, 0:side].astype(np.float32) / side
    base = np.stack([np.sin(7 * x + 3 * y), np.cos(5 * y - 2 * x), np.sin(11 * x * y)], axis=-1)
    noise = rng.normal(0.0, 1.0, (side // 8, side // 8, 3)).astype(np.float32).repeat(8, 0).repeat(8, 1)
    rgb = np.clip(127 + 90 * base + 6 * noise, 0, 255).astype(np.uint8)
    image = Image.fromarray(rgb)
    best = b""
    lo, hi = 1, 95
    while lo <= hi:
        quality = (lo + hi) // 2
        buffer = io.BytesIO()
        image.save(buffer, format="JPEG", quality=quality)
        data = buffer.getvalue()
        if not best or abs(len(data) - target_bytes) < abs(len(best) - target_bytes):
            best = data
        lo, hi = (quality + 1, hi) if len(data) < target_bytes else (lo, quality - 1)
    return best


def rss_mb(pid: int, field: str = "VmRSS") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise LookupError(f"{field} of process {pid}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(repo: Path, overrides: list[str], runs: Path) -> tuple[subprocess.Popen, int]:
    port = free_port()
    command = [sys.executable, "-m", "decovln", *SERVER, f"serve.port={port}", f"paths.runs={runs}",
               f"hydra.run.dir={runs / 'serve'}", *overrides]
    env = {**os.environ, "PYTHONPATH": str(repo), "WANDB_MODE": "disabled"}
    log = runs / "server.log"
    with log.open("w") as out:
        server = subprocess.Popen(command, cwd=repo, env=env, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"the server exited with {server.returncode}: {log.read_text()[-2000:]}")
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1).read()
            return server, port
        except OSError:
            time.sleep(0.5)
    server.kill()
    raise RuntimeError("the server did not answer /health within 180 s")


def attack(port: int, side: int, jpeg: bytes, frames: int) -> tuple[dict[str, object], collections.Counter]:
    """The chunk that answers the ``act`` after the frames (``{}`` if none came) and the error codes."""
    errors: collections.Counter = collections.Counter()
    with connect(f"ws://127.0.0.1:{port}", proxy=None, compression=None, max_size=None) as ws:
        ws.send(protocol.pack(protocol.hello("walk to the kitchen", protocol.Camera(side, side, 90.0))))
        welcome = protocol.unpack(ws.recv(timeout=60), 1 << 24)
        if welcome["type"] != "welcome":
            errors[welcome.get("code", welcome["type"])] += 1
            return {}, errors
        for seq in range(frames):
            ws.send(protocol.pack(protocol.frame(seq, 0.1 * seq, {"format": "jpeg", "data": jpeg})))
        ws.send(protocol.pack({"type": "act", "req": 0}))
        while True:
            reply = protocol.unpack(ws.recv(timeout=300), 1 << 24)
            if reply["type"] == "chunk":
                return reply, errors
            errors[reply["code"]] += 1
            if reply.get("req") == 0 or reply.get("fatal"):
                return {}, errors


def measure(repo: Path, overrides: list[str], side: int, jpeg: bytes, frames: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="serve_attack_") as runs:
        server, port = start_server(repo, overrides, Path(runs))
        try:
            time.sleep(1.0)
            rest = rss_mb(server.pid)
            peak, stop = [rest], threading.Event()

            def sample() -> None:
                while not stop.is_set():
                    peak[0] = max(peak[0], rss_mb(server.pid))
                    time.sleep(0.01)

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            start = time.perf_counter()
            chunk, errors = attack(port, side, jpeg, frames)
            seconds = time.perf_counter() - start
            time.sleep(1.0)
            stop.set()
            sampler.join()
            budget = next((o.split("=", 1)[1] for o in overrides if o.startswith("serve.max_bytes=")), None)
            return {"rest": rest, "peak": peak[0], "chunk": chunk, "errors": errors, "seconds": seconds,
                    "budget": "the checkout's default" if budget is None else f"{int(budget) / MIB:.0f} MiB"}
        finally:
            server.terminate()
            server.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--side", type=int, default=4096, help="declared camera side, px")
    parser.add_argument("--jpeg-kb", type=float, default=263.0, help="target size of each JPEG frame")
    parser.add_argument("--row", action="append", default=[],
                        help="LABEL=override,override (serve.* overrides; repeatable); default: two rows")
    parser.add_argument("--repo", type=Path, default=REPO, help="the checkout whose server runs")
    args = parser.parse_args()
    rows = {label: [o for o in spec.split(",") if o] for label, _, spec in (r.partition("=") for r in args.row)}
    jpeg = attack_jpeg(args.side, int(args.jpeg_kb * 1000))
    print(f"attack: {args.side}x{args.side} camera, {args.frames} JPEG frames of {len(jpeg) / 1000:.0f} kB "
          f"({3 * args.side ** 2 / MIB:.0f} MiB decoded each); server from {args.repo}", flush=True)
    table = []
    for label, overrides in (rows or DEFAULT_ROWS).items():
        m = measure(args.repo.resolve(), overrides, args.side, jpeg, args.frames)
        errors = ", ".join(f"{code} {n}" for code, n in sorted(m["errors"].items())) or "-"
        chunk = m["chunk"]
        table.append([label, m["budget"], f"{m['rest']:.0f}", f"{m['peak']:.0f}", f"{m['peak'] - m['rest']:.0f}",
                      str(chunk.get("frames_observed", "-")), str(chunk.get("frames_dropped", "-")), errors,
                      f"{m['seconds']:.1f}"])
        print(f"  {label}: peak {m['peak']:.0f} MB", flush=True)
    columns = ["server", "serve.max_bytes", "RSS at rest MB", "RSS peak MB", "growth MB", "observed", "dropped",
               "errors", "attack s"]
    print_table(f"serve memory attack ({args.frames} frames, {args.side} px camera)", columns, table)


if __name__ == "__main__":
    main()
