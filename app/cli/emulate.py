"""``driftnav emulate``: emulated drifters driven against a running server, a client of it over
REST (nothing of the service is imported)."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys

from app.cli.scenario import parse_assign


def run_emulate(args: argparse.Namespace) -> int:
    """Drive emulated drifters against a running server over REST; print what happened."""
    from app.emulator import EmulatorError, EmulatorOptions, emulate

    try:
        if args.assign:
            assignments = parse_assign(args.assign)
        elif 0 <= args.side_branch <= args.drifters:
            assignments = {"main": args.drifters - args.side_branch, "side": args.side_branch}
        else:
            raise EmulatorError("--side-branch must be between 0 and --drifters")
        if not args.token:
            raise EmulatorError(
                "pass an operator token (planner role) with --token or DRIFTNAV_TOKEN"
            )
        start = dt.datetime.fromisoformat(args.start) if args.start else None
        options = EmulatorOptions(
            url=args.url, token=args.token, mission=args.mission, assignments=assignments,
            speedup=args.speedup, fix_interval=args.fix_interval, seed=args.seed,
            duration=args.duration, prefix=args.prefix, start=start,
            disturbance=args.disturbance, post_interval=args.post_interval,
            sync_interval=args.sync_interval, flush_timeout=args.flush_timeout,
        )  # fmt: skip
        report = emulate(options)
    except (EmulatorError, ValueError) as error:
        print(f"driftnav: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("driftnav: interrupted; fixes still buffered were not sent", file=sys.stderr)
        return 130
    print(json.dumps(report.summary(), indent=2) if args.json else report.text())
    return 0 if report.complete else 1
