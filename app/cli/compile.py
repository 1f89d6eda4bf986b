"""``driftnav compile``: compile the solvers' numba kernels into numba's cache ahead of use.

Compiling them takes about a minute of CPU for each method on this 2-core machine, and every
process that finds no cache compiles them itself: each solver process of a service started on
a fresh install, all at once. ``make run`` (``make kernels``) and the image build run this
first, so those processes load the kernels instead (a few seconds when cached).
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime

WARM_SCENARIO, WARM_RESOLUTION_M = "oxbow", 8.0
"""A small problem that runs every compiled path of a solve and its certificate: our own river,
coarse (its bank, pier and island give every kernel work)."""


def _build_with(method: str) -> float:
    """Seconds to build the warm-up policy with ``method`` (compiling what is not cached)."""
    from app.core.mission import Mission
    from app.core.policy import build_policy
    from app.core.scenarios import get_scenario

    start = time.perf_counter()
    mission = Mission.from_scenario(get_scenario(WARM_SCENARIO), resolution=WARM_RESOLUTION_M)
    window, choice = mission.windows[0], next(iter(mission.path_choices.values()))
    build_policy(mission, window, choice, created=datetime.now(UTC), method=method)
    return time.perf_counter() - start


def run_compile(args: argparse.Namespace) -> int:
    """Build one coarse policy with each solver (``levelset``, ``fast``), each in a process of
    its own so that the two compile at once."""
    methods = ("levelset", "fast")
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(len(methods), mp_context=context) as pool:
        for method, seconds in zip(methods, pool.map(_build_with, methods), strict=True):
            print(f"{method}: kernels ready in {seconds:.1f} s")
    return 0
