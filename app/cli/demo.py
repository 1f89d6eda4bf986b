"""``driftnav demo``: the analytic reachability cases, solved and checked against the exact
solution."""

from __future__ import annotations

import argparse
import time

import numpy as np


def run_demo(args: argparse.Namespace) -> int:
    """Solve the analytic disk cases and print time and error against the exact solution."""
    from app.core.reach import min_time_to_reach
    from app.core.reach.analytic import disk_case

    print(f"MTTR to a 50 m disk in a 1 km square, {args.size}² cells, speed 1 m/s")
    print(
        f"{'case':<8}{'method':<10}{'time s':>9}{'mean err s':>12}{'max err s':>11}{'reachable':>11}"
    )
    for name in ("still", "weak", "strong"):
        case = disk_case(name, args.size)
        for method in ("fast", "levelset"):
            start = time.perf_counter()
            T = min_time_to_reach(
                case.target_sdf, case.u, case.v, case.speed, case.dx, method=method
            )
            elapsed = time.perf_counter() - start
            both = np.isfinite(T) & np.isfinite(case.exact)
            err = np.abs(T[both] - case.exact[both])
            share = np.isfinite(T).mean()
            print(
                f"{name:<8}{method:<10}{elapsed:>9.3f}{err.mean():>12.4f}{err.max():>11.3f}{share:>10.1%}"
            )
    return 0
