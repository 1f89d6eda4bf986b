"""Controller-mode segments of a track and the share of time spent actuating.

The paper's drifters report their mode with every fix (III.D) so that only passive drifting is
used as a flow measurement; how much of a mission that is (the motors-off fraction) is the
figure the controller is designed to maximise.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from app.core.fixes import Fix
from app.core.track.order import canonical_fixes, epoch_us

__all__ = ["ActuatedTime", "Segment", "actuated_fraction", "mode_segments"]


@dataclass(frozen=True)
class Segment:
    """A maximal run of consecutive fixes reporting the same mode.

    Attributes
    ----------
    mode : {"drift", "actuate"}
    start, end : datetime
        Times of the run's first and last fix (UTC); equal for a single fix. The interval
        from ``end`` to the next run's first fix belongs to this run's mode
        (see :func:`actuated_fraction`).
    first_index, last_index : int
        Positions of those fixes in :func:`~app.core.track.order.canonical_fixes` order.
    fixes : tuple of Fix
        The run's fixes, in time order.
    """

    mode: str
    start: datetime
    end: datetime
    first_index: int
    last_index: int
    fixes: tuple[Fix, ...]


def mode_segments(fixes: Iterable[Fix]) -> list[Segment]:
    """Split a track into maximal runs of equal controller mode, in time order.

    Parameters
    ----------
    fixes : iterable of Fix
        One drifter's fixes, any order, repeats allowed (reduced by ``canonical_fixes``).

    Returns
    -------
    list of Segment
        Alternating modes, covering every fix once; empty for no fixes.
    """
    ordered = canonical_fixes(fixes)
    segments = []
    first = 0
    for k in range(1, len(ordered) + 1):
        if k == len(ordered) or ordered[k].mode != ordered[first].mode:
            run = tuple(ordered[first:k])
            segments.append(Segment(run[0].mode, run[0].t, run[-1].t, first, k - 1, run))
            first = k
    return segments


def actuated_fraction(fixes: Iterable[Fix]) -> float:
    """Fraction of the tracked time during which the motors were on.

    Each interval between consecutive fixes is attributed to the mode of the earlier fix: the
    drifter reports the mode its controller chose at that fix, which holds until the next one.
    Long gaps count like any other interval.

    Parameters
    ----------
    fixes : iterable of Fix
        One drifter's fixes, any order, repeats allowed.

    Returns
    -------
    float
        In ``[0, 1]``; 0 for fewer than two fixes or fixes that span no time.
    """
    ordered = canonical_fixes(fixes)
    if not ordered:
        return 0.0
    return ActuatedTime.at(ordered[0]).extended(ordered[1:]).fraction


@dataclass(frozen=True)
class ActuatedTime:
    """Tracked and actuated time of a track up to its ``last`` fix, extendable by the fixes
    after it: :func:`actuated_fraction` of a growing track without reading it again.

    Attributes
    ----------
    last : Fix
        The newest fix counted; the interval to the next belongs to its mode.
    tracked_us, actuated_us : int
        Microseconds from the first fix to ``last``, and of them those actuated (exact).
    """

    last: Fix
    tracked_us: int = 0
    actuated_us: int = 0

    @classmethod
    def at(cls, first: Fix) -> ActuatedTime:
        """A track of one fix: no time yet."""
        return cls(first)

    def extended(self, later: Sequence[Fix]) -> ActuatedTime:
        """With ``later`` counted: fixes after ``last``, in ``canonical_fixes`` order."""
        if not later:
            return self
        run = [self.last, *later]
        steps = np.diff(epoch_us(run))
        actuating = np.array([f.mode == "actuate" for f in run[:-1]])
        return ActuatedTime(
            later[-1],
            self.tracked_us + int(steps.sum()),
            self.actuated_us + int(steps[actuating].sum()),
        )

    @property
    def fraction(self) -> float:
        """``actuated_us / tracked_us``; 0 while no time is tracked."""
        return self.actuated_us / self.tracked_us if self.tracked_us else 0.0
