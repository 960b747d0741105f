"""Probe: can the small VLM read the instruction at all? It learns only each demo's first chunk
(``t = 0``: no history, one frame, the turn the instruction opens with), over several passes.

Held-out chunk accuracy with the episode's own instruction against another episode's tells
whether the path from instruction tokens to the answer works. The frozen tower comes from the
main job's encoder, the sizes are the small-scale ``vlm``'s; held-out houses as in ``task=sft``::

    python -m decovln.tools.probe_first_chunk --demos runs/cache/demos/<key> --encoder runs/cache/encoder/<key>
"""

from __future__ import annotations

import argparse
import json
import random
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from decovln.core.actions import Action
from decovln.core.progress import print_table
from decovln.core.types import FrameRecord, TrainingSample
from decovln.pipeline.graph.demos import EpisodeStore
from decovln.plugins.policies.vlm.policy import VLMPolicy


def first_chunks(store: EpisodeStore, policy: VLMPolicy) -> list[dict]:
    """Per demo: its instruction, its house, the features of its first frame, its first chunk."""
    out = []
    for e in range(len(store)):
        episode = store.load(e)
        target = [Action(int(a)) for a in episode.actions[:4]]
        if Action.STOP in target:
            target = target[: target.index(Action.STOP) + 1]
        features = policy.frame_features([FrameRecord(t=0, rgb=np.array(episode.rgb[0]))])
        out.append({"instruction": episode.instruction, "scene": episode.meta["scene_id"], "features": features,
                    "target": target})
    return out


def sample(item: dict, instruction: str | None = None) -> TrainingSample:
    empty = np.zeros((0,), np.uint8)
    return TrainingSample(instruction=instruction or item["instruction"], memory_rgb=empty, recent_rgb=empty,
                          target=item["target"], memory_features=item["features"], recent_features=item["features"])


@torch.no_grad()
def accuracy(policy: VLMPolicy, items: list[dict], swapped: bool) -> float:
    """Exact-chunk accuracy; ``swapped``: each item read with the instruction of another episode."""
    policy.model.eval()
    correct = 0.0
    for i in range(0, len(items), 32):
        batch = items[i: i + 32]
        texts = [items[(i + j + 7) % len(items)]["instruction"] if swapped else None for j in range(len(batch))]
        correct += float(policy.loss(policy.collate([sample(s, x) for s, x in zip(batch, texts)]))[1]) * len(batch)
    return correct / len(items)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=Path, required=True, help="a demos artifact folder")
    parser.add_argument("--encoder", type=Path, required=True, help="an encoder artifact folder (tiny_clip)")
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--held-out-houses", type=int, default=5)
    parser.add_argument("--lr", type=float, default=1e-3)
    args = parser.parse_args()
    torch.manual_seed(0)
    random.seed(0)
    store = EpisodeStore(args.demos)
    corpus = [json.loads((f / "meta.json").read_text())["instruction"] for f in store.folders]
    policy = VLMPolicy(corpus=corpus, vision_init=str(args.encoder / "model"), vocabulary="symbols", pool=2,
                       history=32, text_hidden=192, text_layers=3, device="cpu")
    items = first_chunks(store, policy)
    held = set(sorted({s["scene"] for s in items})[-args.held_out_houses:])
    train = [s for s in items if s["scene"] not in held]
    val = [s for s in items if s["scene"] in held]
    majority = Counter(tuple(s["target"]) for s in train).most_common(1)[0][0]
    optimizer = torch.optim.AdamW(policy.parameter_groups(args.lr, None), weight_decay=0.01)
    rows = []
    for epoch in range(args.epochs):
        policy.model.train()
        random.shuffle(train)
        for i in range(0, len(train), 16):
            loss, _ = policy.loss(policy.collate([sample(s) for s in train[i: i + 16]]))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        rows.append([epoch + 1, f"{accuracy(policy, val, False):.3f}", f"{accuracy(policy, val, True):.3f}"])
    print_table(f"first chunk of {len(val)} held-out demos ({len(held)} houses); majority chunk scores "
                f"{sum(tuple(s['target']) == majority for s in val) / len(val):.3f}",
                ["passes", "own instruction", "another episode's"], rows)


if __name__ == "__main__":
    main()
