"""Placeholder until the levelset solver lands (being written now)."""

from app.core.reach.problem import Progress, ReachProblem


def solve(problem: ReachProblem, *, progress: Progress | None = None, **options) -> None:
    raise NotImplementedError("levelset solver not written yet")
