"""Admission of connections that have not opened a session yet: a pool apart from the sessions.

A connection waits in the pool from connecting until its ``hello`` opens (or resumes) a session;
then it leaves it, so that connections which never say hello cannot hold what robots with a
session need. The pool holds at most ``size`` connections, of which at most ``per_address`` from
one remote address still waiting for their hello (one whose hello is being answered no longer
counts there), and always has room for one more: a newcomer over either cap takes the place of the
longest-waiting connection of its own address (over ``per_address``), or of the address that holds
most of the pool (the pool full), so that a flood from one address pushes out only its own
connections, and a robot, which says hello as soon as its connection opens, gets to say it. A
connection whose hello is being answered is never pushed out; a newcomer is refused only when every
connection it could replace is.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable
from dataclasses import dataclass


@dataclass
class Waiting:
    """A connection in the pool: its remote address, and whether its hello is being answered."""

    address: str
    greeting: bool = False


class PendingPool:
    def __init__(self, size: int, per_address: int) -> None:
        self.size, self.per_address = size, per_address
        self._waiting: dict[Hashable, Waiting] = {}  # in arrival order: the longest-waiting first

    def __len__(self) -> int:
        return len(self._waiting)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._waiting

    def from_address(self, address: str) -> int:
        """Connections from ``address`` still waiting for their hello (what ``per_address`` caps)."""
        return sum(w.address == address and not w.greeting for w in self._waiting.values())

    def admit(self, key: Hashable, address: str) -> tuple[bool, Hashable | None]:
        """Add ``key`` (a new connection from ``address``): ``(True, None)`` when there was room,
        ``(True, victim)`` when ``victim`` left the pool to make it (close it), ``(False, None)`` when
        every connection it could replace is saying hello (refuse the newcomer)."""
        victim: Hashable | None = None
        if self.from_address(address) >= self.per_address:
            victim = next((k for k, w in self._waiting.items() if w.address == address and not w.greeting), None)
        elif len(self._waiting) >= self.size:
            counts = Counter(w.address for w in self._waiting.values())
            free = [(k, w) for k, w in self._waiting.items() if not w.greeting]
            # the address holding most of the pool; among its connections, the longest waiting (max keeps the first)
            victim = max(free, key=lambda kw: counts[kw[1].address])[0] if free else None
        else:
            self._waiting[key] = Waiting(address)
            return True, None
        if victim is None:
            return False, None
        del self._waiting[victim]
        self._waiting[key] = Waiting(address)
        return True, victim

    def greeting(self, key: Hashable, on: bool) -> None:
        """Mark ``key``'s hello as being answered (``on``) or answered without a session."""
        if key in self._waiting:
            self._waiting[key].greeting = on

    def leave(self, key: Hashable) -> None:
        """``key`` opened a session, or closed."""
        self._waiting.pop(key, None)
