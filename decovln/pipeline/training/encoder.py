"""Pretraining a ``TrainableEncoder`` on (frame, caption) pairs, and measuring it.

Training data come from the simulator only through its interface: random navigable poses with a
random heading on the train scenes, ``render_frame``, and a caption made of the room type at the
pose and the visible objects (instance segmentation), largest first: ``"kitchen: red table, blue
chair"``; each frame's depth comes along for encoders with dense depth supervision. Retrieval is
measured text→frame on val_unseen frames: each distinct caption is a query, every frame with that
caption a positive. For encoders with ``patch_features`` a depth probe (a ridge regression from the
frozen patch tokens to per-cell log1p depth, fitted on train frames) is scored on val_unseen frames
against a per-cell constant, before and after training. The artifact: ``decovln.pipeline.graph.encoder``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from decovln.core.depth import cell_log_depth
from decovln.core.interfaces import Encoder, SceneSemantics, Simulator, TrainableEncoder
from decovln.core.progress import make_progress
from decovln.core.types import AgentState
from decovln.pipeline.loggers import RunLogger


def caption_frame(segmentation: np.ndarray, semantics: SceneSemantics, position: Sequence[float],
                  min_fraction: float, max_objects: int) -> str:
    """Room type at ``position`` plus the visible objects covering >= ``min_fraction`` of the image."""
    room = semantics.room_at(position)
    room_name = room.room_type if room is not None else "hallway"
    ids, counts = np.unique(np.asarray(segmentation).reshape(-1), return_counts=True)
    objects = {o.object_id: o for o in semantics.objects}
    seen = [(c, objects[i]) for i, c in zip(ids.tolist(), counts.tolist())
            if i in objects and c >= min_fraction * segmentation.size]
    seen.sort(key=lambda pair: -pair[0])
    names = list(dict.fromkeys(f"{o.color} {o.category}" for _, o in seen))[:max_objects]
    return f"{room_name}: {', '.join(names)}" if names else room_name


def render_caption_pairs(simulator: Simulator, split: str, frames_per_scene: int, seed: int,
                         min_fraction: float, max_objects: int) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Frames ``[N, H, W, 3]`` at random navigable poses of a split's scenes, their captions and their
    depth (float32 ``[N, H, W, 1]`` metres)."""
    scenes = simulator.scene_ids(split)
    rng = np.random.default_rng([seed, len(split), sum(map(ord, split))])
    images, captions, depths = [], [], []
    with make_progress("frame") as progress:
        task = progress.add_task(f"render {split}", total=len(scenes) * frames_per_scene)
        for scene_id in scenes:
            semantics = simulator.load_scene(scene_id)
            for _ in range(frames_per_scene):
                xy = simulator.sample_navigable_point(rng)
                frame = simulator.render_frame(AgentState(np.asarray(xy, dtype=np.float64), float(rng.uniform(-math.pi, math.pi))))
                images.append(frame["rgb"])
                depths.append(frame["depth"])
                captions.append(caption_frame(frame["segmentation"], semantics, xy, min_fraction, max_objects))
                progress.advance(task)
    return np.stack(images), captions, np.stack(depths).astype(np.float32)


def depth_probe(encoder: Encoder, train_images: np.ndarray, train_depth: np.ndarray, val_images: np.ndarray,
                val_depth: np.ndarray, cells: int = 1, ridge: float = 1e-3,
                chunk: int = 256) -> dict[str, float]:
    """How much depth a linear read-out finds in frozen ``encoder.patch_features``.

    A closed-form ridge regression (shared by all patches, intercept included, penalty ``ridge`` x
    mean feature variance) from each patch token to the log1p mean depth of its ``cells x cells``
    cells is fitted on the train frames; on the val frames the mean absolute error in metres (expm1
    of the prediction) is returned beside that of a constant baseline (each cell's train mean of
    log1p depth).
    """

    def batches(images: np.ndarray, depth: np.ndarray) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        for i in range(0, len(images), chunk):
            features = encoder.patch_features(images[i : i + chunk]).double()
            grid = math.isqrt(features.shape[1])
            if grid * grid != features.shape[1]:
                raise ValueError(f"patch_features gave {features.shape[1]} tokens, not a square grid")
            yield features, cell_log_depth(depth[i : i + chunk], grid, cells).double()

    stats = None
    for x, y in batches(train_images, train_depth):
        rows_x, rows_y = x.flatten(0, 1), y.flatten(0, 1)
        batch = [len(y), y.sum(0), len(rows_x), rows_x.sum(0), rows_y.sum(0),
                 rows_x.T @ rows_x, rows_x.T @ rows_y]
        stats = batch if stats is None else [a + b for a, b in zip(stats, batch)]
    frames, cell_sum, n, sum_x, sum_y, sum_xx, sum_xy = stats
    mean_x, mean_y = sum_x / n, sum_y / n
    cov_xx = sum_xx - n * torch.outer(mean_x, mean_x)
    cov_xy = sum_xy - n * torch.outer(mean_x, mean_y)
    penalty = ridge * torch.trace(cov_xx) / len(cov_xx)
    weights = torch.linalg.solve(cov_xx + penalty * torch.eye(len(cov_xx), dtype=cov_xx.dtype), cov_xy)
    constant = torch.expm1(cell_sum / frames)
    probe_error = constant_error = 0.0
    count = 0
    for x, y in batches(val_images, val_depth):
        truth = torch.expm1(y)
        probe_error += float((torch.expm1((x - mean_x) @ weights + mean_y) - truth).abs().sum())
        constant_error += float((constant - truth).abs().sum())
        count += truth.numel()
    return {"MAE": probe_error / count, "constant MAE": constant_error / count,
            "cells": float(constant.numel()), "frames": float(len(val_images))}


def retrieval(encoder: Encoder, images: np.ndarray, captions: Sequence[str], ks: Sequence[int] = (1, 5)) -> dict[str, float]:
    """Text→frame recall@k over distinct captions (positives: all frames with that caption) and chance."""
    queries = list(dict.fromkeys(captions))
    positives = torch.tensor([[c == q for c in captions] for q in queries])
    sims = encoder.encode_texts(queries) @ encoder.encode_images(images).T
    order = sims.argsort(dim=1, descending=True)
    n = len(captions)
    out: dict[str, float] = {"queries": float(len(queries)), "frames": float(n)}
    for k in ks:
        hits = positives.gather(1, order[:, :k]).any(dim=1).float()
        p = positives.sum(dim=1).tolist()
        # chance: 1 - C(n - p, k) / C(n, k) for a random ranking
        chance = [1.0 - math.comb(n - pi, k) / math.comb(n, k) if k <= n else 1.0 for pi in p]
        out[f"R@{k}"] = float(hits.mean())
        out[f"chance R@{k}"] = float(np.mean(chance))
    return out


def train_encoder(encoder: TrainableEncoder, images: np.ndarray, captions: Sequence[str], seed: int,
                  logger: RunLogger | None = None, depth: np.ndarray | None = None) -> list[float]:
    """AdamW with a cosine schedule over ``epochs`` of shuffled batches of ``pretrain_loss`` (given the
    frames' ``depth`` when not ``None``); returns the loss per epoch."""
    opts = encoder.pretrain_options
    rng = np.random.default_rng(seed)
    model = encoder.module()
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=opts["lr"], weight_decay=opts["weight_decay"])
    batch = min(opts["batch_size"], len(images))
    steps_per_epoch = max(1, len(images) // batch)
    total = opts["epochs"] * steps_per_epoch
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: min(1.0, (s + 1) / max(1, total // 20)) * 0.5 * (1 + math.cos(math.pi * s / total)))
    captions = list(captions)
    epoch_losses = []
    model.train()
    step = 0
    with make_progress("step") as progress:
        task = progress.add_task("pretrain encoder", total=total)
        for epoch in range(opts["epochs"]):
            perm = rng.permutation(len(images))
            losses = []
            for b in range(steps_per_epoch):
                idx = perm[b * batch : (b + 1) * batch]
                loss = encoder.pretrain_loss(images[idx], [captions[i] for i in idx],
                                             None if depth is None else depth[idx])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                optimizer.step()
                schedule.step()
                losses.append(float(loss.detach()))
                step += 1
                progress.update(task, advance=1, description=f"pretrain encoder (epoch {epoch + 1}, loss {losses[-1]:.3f})")
            epoch_losses.append(float(np.mean(losses)))
            if logger is not None:
                logger.log_metrics({"encoder/train_loss": epoch_losses[-1], "encoder/epoch": epoch + 1}, step=step)
    model.eval()
    return epoch_losses
