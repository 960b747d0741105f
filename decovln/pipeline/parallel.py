"""Rollouts over several processes: each worker builds its parts once per call and runs the one loop.

``run_rollouts(job, episodes, num_workers)`` splits the episodes into small batches; a worker
(``spawn``ed, one torch thread) takes batches from a shared queue and returns ``EpisodeResult``s,
which the main process gathers under a progress bar. With ``num_workers <= 1`` everything runs
in-process. Parts are described by a picklable ``RolloutJob`` whose ``build`` makes them. A worker
builds them inside its first batch of a call, not in the pool's initializer, so a part that fails to
build (a bad option, a corrupt checkpoint) raises its own error in the main process instead of the
pool respawning the worker forever. The pool outlives the call: each call sends its own job, and
when it ends every worker closes and drops that call's parts (``release_parts``, run once on each
worker by ``on_each_worker``), so idle workers hold no policy while the job trains, and a job's many
rollout phases (evaluations, weight selection, correction rounds) pay the workers' start and imports
once (``shutdown`` ends the pool; so does any error or Ctrl-C, and the interpreter's exit). A worker exits
by itself within a second of its parent dying (``exit_with_parent``), so a killed run leaves no
rollouts running, and it ignores Ctrl-C: the parent, interrupted, terminates the pool (one
traceback, not one per worker). In a process whose default start method is not one of Python's own
(a job of ``hydra/launcher=joblib`` runs in a loky worker, default ``loky``), the default is set to
``spawn`` first: a spawned worker restores its parent's default before anything else and knows no other.
"""

from __future__ import annotations

import atexit
import gc
import itertools
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from decovln.core.progress import track
from decovln.core.rollout import EpisodeResult, RolloutHook, rollout
from decovln.core.types import Episode


@dataclass
class RolloutParts:
    sims: list[Any]
    policy: Any
    make_memory: Callable[[], Any]
    encoder: Any = None
    expert: Any = None
    hooks: Sequence[RolloutHook] = ()
    per_step: bool = False
    step_limit: int | None = None
    action_steps: int | None = None


@dataclass
class RolloutJob:
    """A picklable recipe: ``builder(**kwargs)`` returns the ``RolloutParts`` of one worker."""

    builder: Callable[..., RolloutParts]
    kwargs: dict[str, Any]
    keep_frames: int = 0  # keep frames of the first N episodes (by position in the episode list)

    def build(self) -> RolloutParts:
        return self.builder(**self.kwargs)


_WORKER: tuple[int, RolloutJob, RolloutParts] | None = None  # a worker's (call, job, parts)
_POOL: tuple[int, Any] | None = None  # the main process's (workers, pool)
_CALLS = itertools.count()


PARENT_POLL_S = 0.5


def exit_with_parent(poll_s: float = PARENT_POLL_S) -> threading.Thread:
    """Watch the parent from a daemon thread and end this process as soon as it is gone (a worker
    orphaned by a killed run is re-parented, so its parent pid changes)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread


_BARRIER: Any = None  # a worker's barrier of all the pool's workers (``on_each_worker``)
EACH_WORKER_TIMEOUT_S = 120.0


def _init_worker(barrier: Any = None) -> None:
    global _BARRIER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with_parent()
    torch.set_num_threads(1)
    _BARRIER = barrier


def _each(fn: Callable[[], Any]) -> Any:
    """A task of ``on_each_worker``: hold this worker until every worker holds one, so none takes two."""
    try:
        return fn()
    finally:
        _BARRIER.wait(EACH_WORKER_TIMEOUT_S)


def on_each_worker(fn: Callable[[], Any]) -> list[Any]:
    """``fn()`` (picklable) run once in each worker of the running pool; ``[]`` when none runs."""
    if _POOL is None:
        return []
    num_workers, pool = _POOL
    return pool.map(_each, [fn] * num_workers, chunksize=1)


def holds_parts() -> bool:
    """In a worker: whether it holds the built parts of a call."""
    return _WORKER is not None


def release_parts() -> None:
    """Close and drop the parts of the last call (its simulators, its policy's memory): in a worker
    when a call ends, in-process when its rollouts end."""
    global _WORKER
    if _WORKER is not None:
        parts, _WORKER = _WORKER[2], None
        _close(parts)
        del parts
        gc.collect()
        if torch.cuda.is_available():
            torch.cuda.empty_cache()


def _start_pool(ctx: Any, num_workers: int) -> Any:
    """The worker pool, its processes spawned with Ctrl-C ignored (an ignored signal stays ignored in
    a spawned process, so also while it imports); the parent's own handler is put back at once."""
    options = dict(initializer=_init_worker, initargs=(ctx.Barrier(num_workers),))
    if threading.current_thread() is not threading.main_thread():  # only the main thread sets handlers
        return ctx.Pool(num_workers, **options)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return ctx.Pool(num_workers, **options)
    finally:
        signal.signal(signal.SIGINT, previous)


def _pool(num_workers: int) -> Any:
    """The running pool of ``num_workers`` workers, started (spawned) if there is none of that size."""
    global _POOL
    if _POOL is None or _POOL[0] != num_workers:
        shutdown()
        if mp.get_start_method(allow_none=True) not in (None, *mp.get_all_start_methods()):
            mp.set_start_method("spawn", force=True)
        _POOL = (num_workers, _start_pool(mp.get_context("spawn"), num_workers))
    return _POOL[1]


def shutdown() -> None:
    """End the worker pool, if one runs (the next ``run_rollouts`` with workers starts another)."""
    global _POOL
    if _POOL is not None:
        pool, _POOL = _POOL[1], None
        pool.terminate()
        pool.join()


atexit.register(shutdown)


def _close(parts: RolloutParts) -> None:
    for sim in parts.sims:
        sim.close()


def _worker_batch(task: tuple[int, RolloutJob, list[tuple[int, Episode]]]) -> list[EpisodeResult]:
    """A pool worker's batch of call ``task[0]``: the parts of an earlier call (if still held) are
    released and this call's built first."""
    global _WORKER
    call, job, batch = task
    if _WORKER is None or _WORKER[0] != call:
        release_parts()
        _WORKER = (call, job, job.build())
    return _run_batch(batch)


def _run_batch(batch: list[tuple[int, Episode]],
               on_result: Callable[[EpisodeResult], None] | None = None) -> list[EpisodeResult]:
    assert _WORKER is not None
    _, job, parts = _WORKER
    keep = {e.episode_id for i, e in batch if i < job.keep_frames}
    return rollout(
        parts.sims,
        [e for _, e in batch],
        parts.policy,
        parts.make_memory,
        encoder=parts.encoder,
        expert=parts.expert,
        hooks=parts.hooks,
        keep_frames=lambda e: e.episode_id in keep,
        on_result=on_result,
        per_step=parts.per_step,
        step_limit=parts.step_limit,
        action_steps=parts.action_steps,
    )


def _polled(results: Any, poll_s: float = PARENT_POLL_S) -> Iterator[Any]:
    """A pool's results, waited for ``poll_s`` at a time: a Ctrl-C that the kernel hands to another
    thread of this process (the pool's, the progress bar's) only sets Python's flag, and a main
    thread blocked without a timeout would raise it when the next result comes (a minute later)."""
    while True:
        try:
            yield results.next(timeout=poll_s)
        except StopIteration:
            return
        except mp.TimeoutError:
            continue


def run_rollouts(
    job: RolloutJob,
    episodes: Sequence[Episode],
    num_workers: int = 1,
    batch_episodes: int = 8,
    description: str = "rollouts",
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """Run every episode once; results come back in the order of ``episodes``. ``on_result`` is
    called in this process with each result as soon as it is here (in-process: as the episode ends;
    with workers: as its batch ends), e.g. to append it to a file a killed run resumes from."""
    indexed = list(enumerate(episodes))
    batches = [indexed[i: i + batch_episodes] for i in range(0, len(indexed), batch_episodes)]
    results: list[EpisodeResult] = []
    if num_workers <= 1:
        global _WORKER
        _WORKER = (-1, job, job.build())
        try:
            for batch in track(batches, description, unit="batch"):
                results.extend(_run_batch(batch, on_result))
        finally:
            release_parts()
    else:
        pool, call = _pool(num_workers), next(_CALLS)
        tasks = [(call, job, batch) for batch in batches]
        try:
            for batch_results in track(_polled(pool.imap_unordered(_worker_batch, tasks)), description, len(batches), "batch"):
                results.extend(batch_results)
                for result in batch_results if on_result is not None else ():
                    on_result(result)
            on_each_worker(release_parts)  # idle workers hold no policy (a GPU's memory) while the job trains
        except BaseException:
            shutdown()
            raise
    order = {e.episode_id: i for i, e in enumerate(episodes)}
    return sorted(results, key=lambda r: order[r.episode_id])
