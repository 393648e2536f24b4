"""Config of the ``report`` stage (section ``report``): the browsable ``reports/index.html``."""

from __future__ import annotations

from dataclasses import dataclass

from kw.config import check


@dataclass
class ReportConfig:
    """What ``reports/index.html`` shows (section ``report``)."""

    # episodes per suite shown as side-by-side videos (ground truth | KeyWorld | oracle key frames)
    videos_per_suite: int = 2
    scale: int = 4  # each video panel enlarged this many times (nearest neighbour): 64 px frames at 256

    def __post_init__(self) -> None:
        check(self.videos_per_suite >= 0, "report.videos_per_suite", self.videos_per_suite, "must be >= 0")
        check(self.scale >= 1, "report.scale", self.scale, "must be >= 1")
