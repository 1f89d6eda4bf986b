"""Time a full policy build for the demo fork: both MTTR solves, heading, regions, contours.

Usage: ``.venv/bin/python bench/policy.py [--resolution 2] [--method fast] [--repeat 3]``.
Prints per-stage times of the best run, the file size and the grid size.
"""

from __future__ import annotations

import argparse
import datetime as dt
import time

from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.scenarios import DEMO


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", type=float, default=2.0, help="grid resolution, m")
    parser.add_argument("--method", default="fast", choices=("fast", "levelset"))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    start = time.perf_counter()
    mission = Mission.from_scenario(DEMO, resolution=args.resolution)
    setup = time.perf_counter() - start
    window, choice = mission.windows[0], mission.path_choices["side"]
    print(
        f"demo fork at {args.resolution:g} m: {mission.grid.nx} × {mission.grid.ny} = "
        f"{mission.grid.size:,} cells; mission + {len(mission.windows)} currents {setup:.2f} s"
    )
    best = None
    for run in range(args.repeat + 1):  # run 0 loads the compiled kernels
        start = time.perf_counter()
        policy = build_policy(
            mission, window, choice, created=dt.datetime.now(dt.UTC), method=args.method
        )
        data = policy.encode()
        contours = policy.contours()
        total = time.perf_counter() - start
        label = "first" if run == 0 else f"run {run}"
        print(
            f"{label:>6}: {total:6.2f} s  "
            + "  ".join(f"{k} {v:.2f}" for k, v in policy.timings.items())
        )
        if run and (best is None or total < best):
            best = total
    print(
        f"best warm build (solves + heading + regions + file + contours): {best:.2f} s; "
        f"file {len(data):,} B; {len(contours['features'])} contour features; "
        f"report {policy.report()}"
    )


if __name__ == "__main__":
    main()
