"""Tables of robot runs: waiting ratio (and how much of it is the wait for the first chunk), decision
latency split, bandwidth, drops, SR / SPL. An episode that lost its server is counted apart (``server
lost``) and never enters SR / SPL: it did not run to its end."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from decovln.serve.robot import RobotEpisode

LATENCY_PARTS = ("rtt_s", "network_s", "queue_s", "encode_s", "select_s", "generate_s")
SUMMARY_COLUMNS = ["waiting ratio", "first chunk s", "waiting after it", "episode s (sim / wall)", "decisions", "bytes/frame", "frames dropped",
                   "watchdog stops", "server lost", "SR", "SPL"]
LATENCY_COLUMNS = ["p50 / p95 ms"] + [p.removesuffix("_s") for p in LATENCY_PARTS]


def summary_row(results: Sequence[RobotEpisode]) -> list[str]:
    """One row of ``SUMMARY_COLUMNS`` over the episodes of one configuration."""
    duration = sum(r.duration_s for r in results)
    frames = sum(r.frames_sent for r in results)
    started = [r for r in results if r.decisions]
    scored = [r for r in results if not r.server_lost]
    after = sum(r.duration_s - r.first_chunk_s for r in started)
    return [
        f"{sum(r.waiting_s for r in results) / max(duration, 1e-9):.1%}",
        f"{np.mean([r.first_chunk_s for r in started]):.2f}" if started else "-",
        f"{sum(r.waiting_after_first_s for r in started) / after:.1%}" if after > 0 else "-",
        f"{np.mean([r.duration_s for r in results]):.1f} / {np.mean([r.wall_s for r in results]):.1f}",
        str(sum(len(r.decisions) for r in results)),
        f"{sum(r.frame_bytes for r in results) / max(1, frames):.0f}",
        f"{sum(r.frames_dropped for r in results)} of {sum(r.frames_taken for r in results)}",
        str(sum(r.watchdog_stops for r in results)),
        f"{len(results) - len(scored)} of {len(results)}",
        f"{np.mean([r.metrics['sr'] for r in scored]):.2f}" if scored else "-",
        f"{np.mean([r.metrics['spl'] for r in scored]):.2f}" if scored else "-",
    ]


def latency_row(results: Sequence[RobotEpisode]) -> list[str]:
    """Decision latency p50 / p95 in ms per part (``LATENCY_COLUMNS`` after the label)."""
    decisions = [d for r in results for d in r.decisions]
    cells = []
    for part in LATENCY_PARTS:
        values = np.array([d[part] for d in decisions]) * 1000 if decisions else np.array([np.nan])
        cells.append(f"{np.percentile(values, 50):.1f} / {np.percentile(values, 95):.1f}")
    return cells
