"""`[recording]`: where and how the station records its bus."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecordingSection:
    """`[recording]`: every bus topic to one MCAP file per run."""

    enabled: bool = True
    folder: str = "recordings"
    flush_interval: float = 0.5  # s; a killed process loses at most this much (plus one tick)
    foxglove: bool = True  # also record the Foxglove-schema view (poses at 10 Hz, scene updates)

    def validate(self) -> None:
        if not 0.05 <= self.flush_interval <= 1.0:
            raise ValueError("flush_interval: must be within 0.05..1 s")
