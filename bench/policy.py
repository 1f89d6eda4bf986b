"""Build every policy of a scenario and report what its safety certificate found.

Usage: ``.venv/bin/python bench/policy.py [--scenario demo] [--resolution 4] [--method levelset]``.
Per (window, path choice): the solves' and the certificate's seconds, the certificate's
violations *before* repair (target 0), worst excess and beachable cells outside ``D``, and the
feasibility report; then the total time of all policies (target for the demo at 4 m: ≤ 15 s)
and the certificate's share of it. A first build loads the compiled kernels and is not counted.
"""

from __future__ import annotations

import argparse
import datetime as dt
import time

from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.reach import DEFAULT_METHOD, METHODS
from app.core.scenarios import SCENARIOS, get_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="demo", choices=sorted(SCENARIOS))
    parser.add_argument("--resolution", type=float, help="grid resolution, m (scenario default)")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=METHODS)
    args = parser.parse_args()

    start = time.perf_counter()
    mission = Mission.from_scenario(get_scenario(args.scenario), resolution=args.resolution)
    print(
        f"{args.scenario} at {mission.grid.dx:g} m: {mission.grid.nx} × {mission.grid.ny} = "
        f"{mission.grid.size:,} cells; mission + {len(mission.windows)} currents "
        f"{time.perf_counter() - start:.2f} s; method {args.method}"
    )
    now = dt.datetime.now(dt.UTC)
    first = mission.windows[0], next(iter(mission.path_choices.values()))
    build_policy(mission, *first, created=now, method=args.method)  # loads the kernels

    header = (
        f"{'window':<10}{'choice':<8}{'total s':>8}{'V_shore':>8}{'V_center':>9}{'cert':>7}"
        f"{'checked':>9}{'violations':>11}{'worst s':>8}{'missed D':>9}{'feasible':>9}"
        f"{'failing':>8}{'cut off':>8}"
    )
    print(header)
    total = certifying = 0.0
    for window in mission.windows:
        for name, choice in mission.path_choices.items():
            clock = time.perf_counter()
            policy = build_policy(mission, window, choice, created=now, method=args.method)
            policy.encode()
            policy.contours()
            elapsed = time.perf_counter() - clock
            total += elapsed
            t, cert, report = policy.timings, policy.certificate, policy.report()
            certifying += cert.seconds
            print(
                f"{window.name:<10}{name:<8}{elapsed:>8.2f}{t['v_shore_s']:>8.2f}"
                f"{t['v_center_s']:>9.2f}{cert.seconds:>7.2f}{cert.cells_checked:>9,}"
                f"{cert.violations:>11}{cert.worst_excess_s:>8.1f}"
                f"{cert.beachable_outside_danger:>9}{report['ok']!s:>9}"
                f"{report['failing_cells']:>8}{report['cut_off_cells']:>8}"
            )
    count = len(mission.windows) * len(mission.path_choices)
    print(
        f"all {count} policies (solves, certificate, heading, regions, file, contours): "
        f"{total:.2f} s; certificate {certifying:.2f} s = {certifying / total:.0%} of it"
    )


if __name__ == "__main__":
    main()
