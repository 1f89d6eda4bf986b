"""``driftnav policy build`` writes a scenario's policy files with their contours and reports;
``driftnav policy inspect`` prints a file's header and the report beside it."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from app.cli.scenario import load_mission


def run_policy_build(args: argparse.Namespace) -> int:
    """Write one policy file per (window, path choice), its contours and its report
    (feasibility and safety certificate, ``<stem>.report.json``, read by ``policy inspect``)."""
    from app import cli  # its _build, looked up at each call: see app/cli/__init__.py
    from app.core.policyfile import policy_id

    mission = load_mission(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    windows = [mission.window(args.window)] if args.window else mission.windows
    for window in windows:
        start = time.perf_counter()
        for name, policy in cli._build(mission, window, args.method).items():
            data = policy.encode()
            stem = f"{mission.name}-{window.name}-{name}"
            (out / f"{stem}.dnp").write_bytes(data)
            (out / f"{stem}.geojson").write_text(json.dumps(policy.contours()))
            report = {"id": policy_id(data), **policy.report()}
            (out / f"{stem}.report.json").write_text(json.dumps(report, indent=2))
            cert = report["certificate"]
            print(
                f"{stem}.dnp  {len(data):>8} B  sha256 {policy_id(data)[:16]}…  "
                f"feasible={report['ok']}  certified={cert['ok']} "
                f"({cert['violations_before_repair']} violations before repair)"
            )
        print(f"  window {window.name}: {time.perf_counter() - start:.2f} s")
    return 0


def run_policy_inspect(args: argparse.Namespace) -> int:
    from app.core.onboard import OnboardPolicy
    from app.core.onboard.format import MAX_CELLS

    path = Path(args.file)
    limit = 7 * MAX_CELLS  # two uint16 time planes, an int8 heading pair and the safe bits
    if path.stat().st_size > limit:
        print(
            f"driftnav: {path} is {path.stat().st_size:,} bytes, larger than any v1 policy file",
            file=sys.stderr,
        )
        return 2
    data = path.read_bytes()
    policy = OnboardPolicy.decode(data)
    meta = policy.meta
    header = {
        "id": policy.id,
        "bytes": len(data),
        "mission": meta.mission,
        "window": meta.window,
        "path_choice": meta.path_choice,
        "validity": {
            "kind": meta.validity.kind,
            "start": meta.validity.start,
            "end": meta.validity.end,
        },
        "grid": dataclasses.asdict(meta.grid),
        "speeds_m_s": {"a_max": meta.a_max, "b_max": meta.b_max, "a_push": meta.a_push},
        "thresholds_s": {"center": meta.center_s, "shore": meta.shore_s},
        "created": meta.created.isoformat(),
        "report": _policy_report(path, policy.id),
    }
    print(json.dumps(header, indent=2))
    return 0


def _policy_report(path: Path, file_id: str) -> dict | str:
    """The feasibility and certificate report ``policy build`` wrote beside ``path``, or why
    there is none: the file itself carries only the certified values, not the counts."""
    sidecar = path.with_name(path.name.removesuffix(".dnp") + ".report.json")
    if not sidecar.is_file():
        return f"no {sidecar.name} beside the file: its certificate is unknown here"
    if sidecar.stat().st_size > 1 << 20:
        return f"{sidecar.name} is over 1 MiB: not a report of driftnav policy build"
    try:
        report = json.loads(sidecar.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        return f"{sidecar.name} is not valid JSON ({e})"
    if not isinstance(report, dict) or not isinstance(report.get("certificate"), dict):
        return f"{sidecar.name} has no certificate"
    if report.get("id") != file_id:
        return f"{sidecar.name} is the report of another file (id {str(report.get('id'))[:16]}…)"
    return report
