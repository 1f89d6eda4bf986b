"""What the offline commands share: the scenario's mission, its policies and its fleet, read from
the command's options."""

from __future__ import annotations

import argparse
import datetime as dt


def load_mission(args: argparse.Namespace):
    from app.core.mission import Mission
    from app.core.scenarios import get_scenario

    return Mission.from_scenario(get_scenario(args.scenario), resolution=args.resolution)


def build_policies(mission, window, method: str):
    from app.core.policy import build_policy

    created = dt.datetime.now(dt.UTC)
    return {
        name: build_policy(mission, window, choice, created=created, method=method)
        for name, choice in mission.path_choices.items()
    }


def parse_assign(items: list[str]) -> dict[str, int]:
    """``--assign NAME=COUNT`` options as drifters per path choice; ``ValueError`` names a bad
    one."""
    assignments = {}
    for item in items:
        name, _, count = item.partition("=")
        if not name or not count.isdigit():
            raise ValueError(f"--assign takes NAME=COUNT, got {item!r}")
        assignments[name] = int(count)
    return assignments


def fleet_assignments(args: argparse.Namespace) -> dict[str, int]:
    """Drifters per path choice of ``driftnav simulate``: ``--assign``, else ``--drifters``
    split by ``--side-branch`` (the demo's choices), else the scenario's own assignments."""
    from app.core.scenarios import get_scenario

    scenario = get_scenario(args.scenario)
    if args.assign:
        try:
            assignments = parse_assign(args.assign)
        except ValueError as error:
            raise SystemExit(str(error)) from None
    elif args.side_branch is not None:
        drifters = 30 if args.drifters is None else args.drifters
        if not 0 <= args.side_branch <= drifters:
            raise SystemExit("--side-branch must be between 0 and --drifters")
        assignments = {"main": drifters - args.side_branch, "side": args.side_branch}
    elif args.drifters is not None:
        raise SystemExit(
            "--drifters goes with --side-branch; give --assign NAME=COUNT per path choice, or "
            f"neither for the scenario's own fleet {scenario.assignments}"
        )
    else:
        assignments = dict(scenario.assignments)
    unknown = sorted(set(assignments) - set(scenario.path_choices))
    if unknown:
        raise SystemExit(
            f"scenario {scenario.name!r} has no path choice {unknown}; it has "
            f"{sorted(scenario.path_choices)}"
        )
    return assignments
