"""Placeholder until the fast solver lands (being written now)."""

from app.core.reach.problem import Progress, ReachProblem


def solve(problem: ReachProblem, *, progress: Progress | None = None, **options) -> None:
    raise NotImplementedError("fast solver not written yet")
