"""Command line: ``driftnav demo`` (more commands arrive with the service)."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _demo(args: argparse.Namespace) -> int:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="driftnav", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="solve the analytic reachability cases")
    demo.add_argument("--size", type=int, default=201, help="cells per side (default 201)")
    demo.set_defaults(run=_demo)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
