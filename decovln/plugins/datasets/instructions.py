"""Natural-language instructions from a path's facts: R2R-style (short) and RxR-style (detailed).

An instruction is a sequence of clauses in walking order (start orientation, turns, rooms entered
through doorways with ordinals, landmarks passed with their side, the stop landmark), each drawn
from several paraphrase templates, grouped into sentences with varied connectives. Optional clauses
(landmarks, room descriptions, distances) are sampled until the word count falls in the style's
range.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from decovln.core.interfaces import SceneSemantics
from decovln.plugins.datasets.path_analysis import PathFacts, analyse_path, describe_object

WORD = re.compile(r"[A-Za-z0-9']+")
ORDINALS = {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth"}
NUMBERS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight", 9: "nine", 10: "ten"}


@dataclass(frozen=True)
class InstructionStyle:
    words: tuple[int, int]
    sentences: tuple[int, int]
    detailed: bool


STYLES = {
    "r2r": InstructionStyle(words=(25, 40), sentences=(2, 4), detailed=False),
    "rxr": InstructionStyle(words=(60, 120), sentences=(4, 10), detailed=True),
}


def count_words(text: str) -> int:
    return len(WORD.findall(text))


@dataclass
class Clause:
    s: float
    text: str
    optional: bool = False
    standalone: bool = False  # a description that forms its own sentence


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(len(options)))]


def _room(name: str) -> str:
    return name.replace("_", " ")


class InstructionGenerator:
    """Writes instructions for paths on one scene's ``SceneSemantics``."""

    def __init__(self, semantics: SceneSemantics, style: str) -> None:
        if style not in STYLES:
            raise ValueError(f"unknown instruction style {style!r}; valid: {sorted(STYLES)}")
        self.semantics = semantics
        self.style = STYLES[style]
        self.room_names = {r.room_id: _room(r.room_type) for r in semantics.rooms}

    def obj(self, o) -> str:
        return describe_object(o, self.semantics, self.room_names)

    # ------------------------------------------------------------------ clauses
    def _start(self, f: PathFacts, rng) -> list[Clause]:
        deg = math.degrees(f.start_turn)
        side = "left" if deg > 0 else "right"
        if abs(deg) < 30:
            verb = _pick(rng, ["walk forward", "go straight ahead", "head forward", "move straight ahead", "walk straight"])
        elif abs(deg) >= 135:
            verb = _pick(rng, ["turn around", "turn back", "turn all the way around", "spin around"])
        else:
            verb = _pick(rng, [f"turn {side}", f"turn to your {side}", f"face {side}", f"make a {side} turn"])
        out = []
        leaving = f.start_room and f.entries
        if leaving and rng.random() < 0.5:
            verb += _pick(rng, [f" and leave the {self.room_names[f.start_room.room_id]}",
                                f" and exit the {self.room_names[f.start_room.room_id]}"])
        if self.style.detailed and f.start_room:
            room = self.room_names[f.start_room.room_id]
            if f.facing_object is not None:
                out.append(Clause(-1.0, _pick(rng, [
                    f"you are standing in the {room}, facing {self.obj(f.facing_object)}",
                    f"you start in the {room} with {self.obj(f.facing_object)} in front of you",
                    f"you begin in the {room}, looking at {self.obj(f.facing_object)}",
                ]), optional=True, standalone=True))
            else:
                out.append(Clause(-1.0, _pick(rng, [f"you are standing in the {room}", f"you start inside the {room}",
                                                     f"you begin in the {room}"]), optional=True, standalone=True))
        out.append(Clause(0.0, verb))
        return out

    def _turn_text(self, direction: str, rng) -> str:
        if direction == "around":
            return _pick(rng, ["turn around", "turn back", "make a u-turn"])
        if direction.startswith("slight"):
            side = direction.split()[1]
            return _pick(rng, [f"bear {side}", f"veer slightly {side}", f"turn slightly {side}", f"keep {side}"])
        return _pick(rng, [f"turn {direction}", f"take a {direction}", f"make a {direction}", f"go {direction}",
                           f"turn to the {direction}", f"hang a {direction}"])

    def _events(self, f: PathFacts, rng, final: bool) -> list[Clause]:
        clauses: list[Clause] = []
        used_turns = set()
        for e in f.entries:
            room = self.room_names[e.room.room_id]
            if e.doorway is not None and e.side is not None:
                near = [i for i, t in enumerate(f.turns)
                        if abs(t.s - e.s) < 1.6 and i not in used_turns and t.direction.endswith(e.side)]
                if near:
                    used_turns.add(min(near, key=lambda i: abs(f.turns[i].s - e.s)))
                if e.ordinal > 1 or rng.random() < 0.3:
                    nth = ORDINALS.get(e.ordinal, "next")
                    text = _pick(rng, [f"take the {nth} door on your {e.side} into the {room}",
                                       f"go through the {nth} doorway on your {e.side} to enter the {room}",
                                       f"use the {nth} door on the {e.side} to get into the {room}"])
                else:
                    text = _pick(rng, [f"take the door on your {e.side} into the {room}",
                                       f"turn {e.side} through the doorway into the {room}",
                                       f"go {e.side} through the door and enter the {room}",
                                       f"enter the {room} through the door on your {e.side}"])
            else:
                text = _pick(rng, [f"enter the {room}", f"walk into the {room}", f"go into the {room}",
                                   f"continue into the {room}", f"step into the {room}"])
                if e.doorway is not None and rng.random() < 0.5:
                    text = _pick(rng, [f"go through the doorway into the {room}", f"pass through the door into the {room}"])
            clauses.append(Clause(e.s, text))
            if self.style.detailed:
                inside = [o for o in self.semantics.objects if o.room_id == e.room.room_id]
                if inside:
                    picks = [inside[i] for i in rng.permutation(len(inside))[: min(2, len(inside))]]
                    names = " and ".join(f"a {o.color} {o.category.replace('_', ' ')}" for o in picks)
                    clauses.append(Clause(e.s + 0.01, _pick(rng, [f"this {room} has {names}", f"you will see {names} here",
                                                                   f"the {room} contains {names}"]), optional=True, standalone=True))
        for i, t in enumerate(f.turns):
            if i in used_turns:
                continue
            text = self._turn_text(t.direction, rng)
            near_lm = [m for m in f.landmarks if abs(m.s - t.s) < 1.0]
            if t.end_of_room and t.room is not None and t.room.room_type == "hallway" and rng.random() < 0.8:
                text = _pick(rng, [f"at the end of the hallway, {text}", f"{text} at the end of the hallway"])
            elif t.end_of_room and t.room is not None and rng.random() < 0.4:
                text = f"{text} when you reach the wall of the {self.room_names[t.room.room_id]}"
            elif near_lm and rng.random() < 0.6:
                text = _pick(rng, [f"{text} at {self.obj(near_lm[0].obj)}", f"{text} when you reach {self.obj(near_lm[0].obj)}"])
            clauses.append(Clause(t.s, text, optional=t.direction.startswith("slight")))
        for m in f.landmarks:
            o = self.obj(m.obj)
            clauses.append(Clause(m.s, _pick(rng, [
                f"pass {o} on your {m.side}", f"walk past {o}, keeping it on your {m.side}", f"go by {o} on your {m.side}",
                f"continue past {o} on your {m.side}", f"keep {o} to your {m.side}", f"walk by {o} on the {m.side}",
            ]), optional=True))
        if self.style.detailed:
            marks = sorted([0.0, f.length] + [c.s for c in clauses if not c.optional])
            for a, b in zip(marks, marks[1:]):
                if b - a >= 2.5:
                    n = NUMBERS.get(int(round(b - a)), "several")
                    clauses.append(Clause(a + 0.02, _pick(rng, [f"walk straight for about {n} metres", f"go forward roughly {n} metres",
                                                               f"continue ahead for about {n} metres"]), optional=True))
        clauses.append(Clause(f.length + 1.0, self._stop(f, rng) if final else self._waypoint(f, rng)))
        return sorted(clauses, key=lambda c: c.s)

    def _stop(self, f: PathFacts, rng) -> str:
        room = self.room_names.get(f.goal_room.room_id) if f.goal_room else None
        if f.goal_object is not None:
            o = self.obj(f.goal_object)
            text = _pick(rng, [f"stop next to {o}", f"wait beside {o}", f"stop in front of {o}", f"stop when you reach {o}",
                               f"halt by {o}", f"your goal is right next to {o}", f"come to a stop near {o}"])
            if room and " in the " not in o and rng.random() < 0.4:
                text += f" in the {room}"
            return text
        if room:
            return _pick(rng, [f"stop in the {room}", f"wait in the middle of the {room}", f"stop once you are inside the {room}"])
        return _pick(rng, ["stop there", "wait there", "that is your goal"])

    def _waypoint(self, f: PathFacts, rng) -> str:
        target = self.obj(f.goal_object) if f.goal_object is not None else (
            f"the {self.room_names[f.goal_room.room_id]}" if f.goal_room else "that spot")
        return _pick(rng, [f"go until you reach {target}", f"make your way to {target}", f"walk up to {target}"])

    # ------------------------------------------------------------------ assembly
    def _render(self, clauses: list[Clause], rng) -> str:
        lo, hi = self.style.sentences
        standalone = sum(c.standalone for c in clauses)
        actions = len(clauses) - standalone
        n = int(rng.integers(min(max(lo - standalone, 1), actions), min(max(hi - standalone, 1), actions) + 1))
        cut_at = set(rng.choice(np.arange(1, actions), size=n - 1, replace=False).tolist()) if n > 1 else set()
        sentences: list[str] = []
        current: list[str] = []
        seen_actions = 0

        def close() -> None:
            if not current:
                return
            text = current[0]
            for p in current[1:]:
                text += _pick(rng, [", then ", " and ", ", and then ", " and then "]) + p
            if after_action and rng.random() < 0.35:
                text = _pick(rng, ["next, ", "then ", "after that, ", "now "]) + text
            sentences.append(text[0].upper() + text[1:] + ".")
            current.clear()

        after_action = False
        for c in clauses:
            if c.standalone:
                close()
                sentences.append(c.text[0].upper() + c.text[1:] + ".")
                after_action = False
                continue
            if seen_actions in cut_at and current:
                close()
                after_action = True
            current.append(c.text)
            seen_actions += 1
        close()
        return " ".join(sentences)

    def generate(self, path: np.ndarray, start_heading: float, rng: np.random.Generator, final: bool = True) -> str:
        """An instruction for walking ``path`` ``[N, 2]`` from ``start_heading``; ``final=False`` ends
        with a waypoint phrase instead of a stop (the first half of a stitched episode)."""
        return self.from_facts(analyse_path(self.semantics, path, start_heading), rng, final)

    def from_facts(self, facts: PathFacts, rng: np.random.Generator, final: bool = True, tries: int = 30) -> str:
        lo, hi = self.style.words
        keep = 1.0 if self.style.detailed else 0.5
        best, best_err = "", math.inf
        for _ in range(tries):
            clauses = self._start(facts, rng) + self._events(facts, rng, final)
            chosen = [c for c in clauses if not c.optional or rng.random() < keep]
            text = self._render(chosen, rng)
            n = count_words(text)
            err = max(lo - n, n - hi, 0)
            if err < best_err:
                best, best_err = text, err
            if err == 0:
                break
            keep = min(1.0, keep + 0.15) if n < lo else max(0.0, keep - 0.2)
        return best
