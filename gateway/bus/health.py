"""Health counters of the frames a node sees (the recording's bus-health series)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FrameCounters:
    """Frames seen by a gateway, by outcome (health counters of the recording)."""

    received: int = 0
    foreign: int = 0
    bad: dict[str, int] = field(default_factory=dict)

    def bad_total(self) -> int:
        return sum(self.bad.values())
