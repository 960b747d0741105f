"""How far apart the two candidates of each held-out weight choice were, and whether the houses could tell.

    python -m decovln.tools.selection_margins runs/cache [more caches ...] [--margin 3]

An SFT with ``sft.select_episodes`` keeps the starting weights or the fine-tuned ones by their SR on
its held-out houses (``selection.json`` in each ``sft/`` entry). Per choice this prints both SRs, the
episodes the fine-tuning won and lost against the starting weights, and the two-sided exact sign
test on those episodes; at the end, how many choices the houses separate at p < 0.05 and how many a
margin rule (keep the fine-tuned weights only when they win by at least ``--margin`` episodes) would
turn.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from decovln.pipeline.graph.selection import CANDIDATES, SELECTION_FILE
from decovln.pipeline.report.render import markdown_table

START, TUNED = CANDIDATES


def sign_test(won: int, lost: int) -> float:
    """Two-sided exact sign test of ``won`` against ``lost`` discordant episodes (ties dropped)."""
    n = won + lost
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(won, lost) + 1)) / 2**n
    return min(1.0, 2 * tail)


def choice(path: Path) -> dict:
    """One ``selection.json``: both SRs, the episodes won and lost by the fine-tuning, the p-value, the weights kept."""
    data = json.loads(path.read_text())
    try:
        start, tuned = (data["candidates"][c]["successes"] for c in (START, TUNED))
    except KeyError as missing:
        sys.exit(f"{path}: no candidate {missing} with 'successes' (a selection.json of another format?)")
    if len(start) != len(tuned):
        sys.exit(f"{path}: the candidates were rolled out on {len(start)} and {len(tuned)} episodes")
    won = sum(t > s for s, t in zip(start, tuned))
    lost = sum(s > t for s, t in zip(start, tuned))
    return {"sft": path.parent.name, "episodes": len(start), "start": 100 * sum(start) / len(start),
            "tuned": 100 * sum(tuned) / len(tuned), "won": won, "lost": lost,
            "p": sign_test(won, lost), "kept": data["kept"]}


def choices(caches: list[Path]) -> list[dict]:
    paths = sorted(p for cache in caches for p in (cache / "sft").glob(f"*/{SELECTION_FILE}"))
    if not paths:
        sys.exit(f"no sft/*/{SELECTION_FILE} under {', '.join(map(str, caches))} (pass a runs' cache folder)")
    return [choice(p) for p in paths]


def summary(rows: list[dict], margin: int) -> str:
    separated = [r for r in rows if r["p"] < 0.05]
    turned = [r for r in rows if r["kept"] == TUNED and r["won"] - r["lost"] < margin]
    return (f"{len(rows)} choices; the held-out houses separate the candidates (sign test, p < 0.05) in "
            f"{len(separated)}, the fine-tuning the better one in {sum(r['won'] > r['lost'] for r in separated)}; "
            f"{sum(r['kept'] == TUNED for r in rows)} kept the fine-tuned weights, of which a margin of "
            f"{margin} episodes would keep the starting weights in {len(turned)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("caches", type=Path, nargs="+", help="cache folders (<paths.runs>/cache)")
    parser.add_argument("--margin", type=int, default=3, help="episodes the fine-tuning must win by (default 3)")
    args = parser.parse_args()
    rows = choices(args.caches)
    header = ["sft", "episodes", "SR start", "SR fine-tuned", "won", "lost", "p (sign test)", "kept"]
    print(markdown_table(header, [[r["sft"], str(r["episodes"]), f"{r['start']:.1f}", f"{r['tuned']:.1f}",
                                   str(r["won"]), str(r["lost"]), f"{r['p']:.3f}", r["kept"]] for r in rows]))
    print(summary(rows, args.margin))


if __name__ == "__main__":
    main()
