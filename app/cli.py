"""Command line of driftnav.

``driftnav serve`` runs the web service, ``driftnav db upgrade`` migrates its database,
``driftnav token create`` makes an operator token; ``driftnav simulate`` rolls a fleet out on a
scenario, ``driftnav policy build`` writes its policy files, ``driftnav policy inspect`` prints a
file's header, ``driftnav demo`` solves the analytic reachability cases; ``driftnav emulate``
drives emulated drifters against a running server; ``driftnav openapi`` prints the API schema.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from app.core.errors import CoreError
from app.core.reach import DEFAULT_METHOD

METRIC_KEYS = ("drifters", "reached_assigned", "beached", "motors_off_fraction")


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


def _mission(args: argparse.Namespace):
    from app.core.mission import Mission
    from app.core.scenarios import get_scenario

    return Mission.from_scenario(get_scenario(args.scenario), resolution=args.resolution)


def _build(mission, window, method: str):
    from app.core.policy import build_policy

    created = dt.datetime.now(dt.UTC)
    return {
        name: build_policy(mission, window, choice, created=created, method=method)
        for name, choice in mission.path_choices.items()
    }


def _parse_assign(items: list[str]) -> dict[str, int]:
    """``--assign NAME=COUNT`` options as drifters per path choice; ``ValueError`` names a bad
    one."""
    assignments = {}
    for item in items:
        name, _, count = item.partition("=")
        if not name or not count.isdigit():
            raise ValueError(f"--assign takes NAME=COUNT, got {item!r}")
        assignments[name] = int(count)
    return assignments


def _fleet(args: argparse.Namespace) -> dict[str, int]:
    """Drifters per path choice of ``driftnav simulate``: ``--assign``, else ``--drifters``
    split by ``--side-branch`` (the demo's choices), else the scenario's own assignments."""
    from app.core.scenarios import get_scenario

    scenario = get_scenario(args.scenario)
    if args.assign:
        try:
            assignments = _parse_assign(args.assign)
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


def _simulate(args: argparse.Namespace) -> int:
    """Build the policies of one window, roll the fleet out controlled and passive, and
    bisect the worst-case wind speed for its robustness margin (unless ``--no-margin``)."""
    from app.core.errors import InvalidInput
    from app.core.planner import (
        fleet_config,
        mission_margin,
        simulate_mission,
        through_tide_start,
        through_tide_summary,
        tide_current,
    )

    assignments = _fleet(args)
    mission = _mission(args)
    window = mission.window(args.window) if args.window else mission.windows[0]
    tide = None
    if args.through_tide:
        try:  # refuses flow-file windows and windows that never end, naming them
            tide = tide_current(mission, through_tide_start(mission, window))
        except InvalidInput as error:
            raise SystemExit(f"--through-tide: {error}") from None
    options = {
        "wind_speed_m_s": mission.b_max if args.wind_speed is None else args.wind_speed,
        "design_b_max_m_s": mission.b_max,
        "current_error": args.current_error,
        "gps_sigma_m": args.gps_sigma,
        "control_period_s": args.control_period,
        "actuator_response_s": args.actuator_response,
    }
    config = fleet_config(
        mission, mission.launch, assignments, seed=args.seed, duration_s=7200.0,
        disturbance=args.disturbance, wind_speed=options["wind_speed_m_s"],
        current_error=args.current_error, gps_sigma=args.gps_sigma,
        control_period=args.control_period, actuator_response=args.actuator_response,
        through_tide=args.through_tide,
    )  # fmt: skip
    if tide is None:
        policies = _build(mission, window, args.method)
        files = {name: p.encode() for name, p in policies.items()}
        feasibility = {name: p.report() for name, p in policies.items()}
    else:  # every window's policies: each drifter selects among them by its clock
        built = {w.name: _build(mission, w, args.method) for w in mission.windows}
        files = {
            name: [built[w.name][name].encode() for w in mission.windows]
            for name in mission.path_choices
        }
        feasibility = {
            name: {w: built[w][name].report() for w in built} for name in mission.path_choices
        }
    runs = {
        controlled: simulate_mission(
            mission, window, files, config, controlled=controlled, tide=tide
        ).metrics()
        for controlled in (True, False)
    }
    margin = None if args.no_margin else mission_margin(mission, window, files, config, tide=tide)
    result = {k: runs[True][k] for k in METRIC_KEYS}
    result["passive"] = {k: runs[False][k] for k in METRIC_KEYS}
    result["robustness_margin_m_s"] = None if margin is None else margin.margin_m_s
    result["window"], result["disturbance"], result["seed"] = (
        window.name,
        args.disturbance,
        args.seed,
    )
    result["options"] = options
    result["robustness"] = None if margin is None else margin.to_dict()
    result["details"] = {"controlled": runs[True], "passive": runs[False]}
    result["feasibility"] = feasibility
    if tide is not None:
        result["through_tide"] = through_tide_summary(
            mission, window, tide, runs[True]["policy_switches"]
        )
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{mission.name}: window {window.name}, disturbance {args.disturbance}, seed {args.seed}")
    print(
        "  wind {wind_speed_m_s:g} m/s (design {design_b_max_m_s:g}), current error "
        "{current_error:g}, GPS sigma {gps_sigma_m:g} m, control period {control_period_s:g} s, "
        "actuator response {actuator_response_s:g} s".format(**options)
    )
    print(f"{'':<22}{'controlled':>12}{'passive':>12}")
    for key in METRIC_KEYS:
        a, b = result[key], result["passive"][key]
        fmt = "{:>12.2f}" if isinstance(a, float) else "{:>12}"
        print(f"{key:<22}" + fmt.format(a) + fmt.format(b))
    for label, run in (("controlled", runs[True]), ("passive", runs[False])):
        print(f"{label} branches: {run['branches']}")
    if tide is not None:
        t = result["through_tide"]
        print(
            f"through the tide from {t['start_utc']} (phase {t['start_phase_deg']:.1f}°, window "
            f"{window.name}): {t['switches']} policy switches at {t['switch_times_s']} s"
        )
    if margin is not None:
        print(_margin_text(margin))
    return 0


def _margin_text(margin) -> str:
    if margin.beached_without_wind:
        return "robustness margin: 0 m/s (a drifter beaches even without wind)"
    if margin.capped:
        return (
            f"robustness margin: at least {margin.upper_m_s:.3f} m/s (no drifter beached at the "
            "highest worst-case wind tried)"
        )
    return (
        f"robustness margin: {margin.margin_m_s:.3f} m/s worst-case wind (none beached; one "
        f"did at {margin.beached_above_m_s:.3f} m/s; {len(margin.probes)} rollouts, "
        f"tolerance {margin.tolerance_m_s:g} m/s)"
    )


def _policy_build(args: argparse.Namespace) -> int:
    """Write one policy file per (window, path choice), its contours and its report
    (feasibility and safety certificate, ``<stem>.report.json``, read by ``policy inspect``)."""
    from app.core.policyfile import policy_id

    mission = _mission(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    windows = [mission.window(args.window)] if args.window else mission.windows
    for window in windows:
        start = time.perf_counter()
        for name, policy in _build(mission, window, args.method).items():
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


def _policy_inspect(args: argparse.Namespace) -> int:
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


def _emulate(args: argparse.Namespace) -> int:
    """Drive emulated drifters against a running server over REST; print what happened."""
    from app.emulator import EmulatorError, EmulatorOptions, emulate

    try:
        if args.assign:
            assignments = _parse_assign(args.assign)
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


def openapi_json() -> str:
    """The service's OpenAPI schema as sorted, indented JSON (``frontend/openapi.json``)."""
    from app.api.app import create_app
    from app.settings import Settings

    schema = create_app(Settings(seed_demo=False)).openapi()
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _openapi(args: argparse.Namespace) -> int:
    """Print the OpenAPI schema, or write it to --output (the frontend's client is made from it)."""
    text = openapi_json()
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


def _service_settings(args: argparse.Namespace):
    from app.settings import Settings

    overrides = {k: getattr(args, k) for k in ("host", "port") if getattr(args, k, None)}
    return Settings(**overrides)


def _db_upgrade(args: argparse.Namespace) -> int:
    settings = _service_settings(args)
    _db_upgrade_quiet(settings)
    print(f"database at head: {settings.url.split('@')[-1]}")
    return 0


def _token_create(args: argparse.Namespace) -> int:
    from app.db import make_engine, make_sessionmaker
    from app.services.tokens import create_token

    _db_upgrade_quiet(settings := _service_settings(args))
    engine = make_engine(settings.url)
    with make_sessionmaker(engine).begin() as session:
        _, secret = create_token(session, args.name, args.role)
    engine.dispose()
    print(secret)
    return 0


def _db_upgrade_quiet(settings) -> None:
    from app.db import upgrade

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.url, settings.migrations_dir)


def _local_admin(settings) -> str:
    """The local admin token kept in the data directory (mode 600), made on first use."""
    from sqlalchemy import select

    from app.db import make_engine, make_sessionmaker
    from app.db.models import ApiToken
    from app.services.tokens import create_token, hash_token

    path = settings.data_dir / "local-admin.token"
    engine = make_engine(settings.url)
    try:
        with make_sessionmaker(engine).begin() as session:
            if path.is_file():
                secret = path.read_text().strip()
                row = session.scalar(
                    select(ApiToken).where(
                        ApiToken.token_hash == hash_token(secret), ApiToken.revoked_at.is_(None)
                    )
                )
                if row is not None:
                    return secret
            _, secret = create_token(session, "local-admin", "admin")
        path.touch(mode=0o600)
        path.write_text(secret + "\n")
        return secret
    finally:
        engine.dispose()


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.api.app import create_app, server_options

    settings = _service_settings(args)
    _db_upgrade_quiet(settings)
    if args.local_admin:
        secret = _local_admin(settings)
        base = f"http://{settings.host}:{settings.port}"
        print(f"driftnav: open the app at {base}/#token={secret}", flush=True)
        print(f"driftnav: API docs {base}/api/v1/docs", flush=True)
        print(f"driftnav: local admin token (kept in {settings.data_dir}/local-admin.token):")
        print(f"  {secret}", flush=True)
        print(f"driftnav: try  curl -H 'Authorization: Bearer {secret}' {base}/api/v1/jobs")
    uvicorn.run(create_app(settings), **server_options(settings))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="driftnav", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="solve the analytic reachability cases")
    demo.add_argument("--size", type=int, default=201, help="cells per side (default 201)")
    demo.set_defaults(run=_demo)

    def scenario_options(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--scenario", default="demo", help="shipped scenario: demo or oxbow (default demo)"
        )
        p.add_argument("--resolution", type=float, help="grid resolution, m (scenario default)")
        p.add_argument("--window", help="tidal window (default: the first; policy build: all)")
        p.add_argument("--method", default=DEFAULT_METHOD, choices=("levelset", "fast"))

    sim = commands.add_parser("simulate", help="roll a fleet out, controlled and passive")
    scenario_options(sim)
    sim.add_argument("--drifters", type=int, help="fleet size with --side-branch (default 30)")
    sim.add_argument(
        "--side-branch", type=int, help="drifters on path choice 'side', the rest on 'main'"
    )
    sim.add_argument(
        "--assign", action="append", metavar="NAME=COUNT",
        help="drifters per path choice, repeatable (default: the scenario's own fleet)",
    )  # fmt: skip
    sim.add_argument("--disturbance", default="constant", choices=("constant", "gusty", "worst"))
    sim.add_argument("--seed", type=int, default=0, help="seeds every random draw (default 0)")
    stress = sim.add_argument_group(
        "stress options", "the simulated world need not be the one the policies were solved for"
    )
    stress.add_argument(
        "--wind-speed", type=float, metavar="M",
        help="magnitude of the simulated disturbance, m/s, for every --disturbance model "
        "(default: the mission's design b̄)",
    )  # fmt: skip
    stress.add_argument(
        "--current-error", type=float, default=0.0, metavar="F",
        help="the simulated current is (1 ± F)·w plus a seeded divergence-free perturbation "
        "of relative RMS F, no flow through banks (default 0)",
    )  # fmt: skip
    stress.add_argument(
        "--gps-sigma", type=float, default=2.0, metavar="M",
        help="GPS error per axis, m (default 2)",
    )  # fmt: skip
    stress.add_argument(
        "--control-period", type=float, default=2.0, metavar="S",
        help="seconds between fixes and controller runs (default 2)",
    )  # fmt: skip
    stress.add_argument(
        "--actuator-response", type=float, default=0.0, metavar="S",
        help="first-order response time of heading and thrust, s (default 0: at once)",
    )  # fmt: skip
    stress.add_argument(
        "--through-tide", action="store_true",
        help="the current follows the tidal discharge through the run (unit flow × Q(t)), "
        "every window's policies are built and each drifter switches policy when its window's "
        "tidal-phase range ends; the run starts 10 min before the --window's range ends",
    )  # fmt: skip
    sim.add_argument(
        "--no-margin", action="store_true",
        help="skip the robustness margin (a bisection of the worst-case wind, about 8 more "
        "rollouts)",
    )  # fmt: skip
    sim.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    sim.set_defaults(run=_simulate)

    policy = commands.add_parser("policy", help="policy files").add_subparsers(
        dest="action", required=True
    )
    build = policy.add_parser("build", help="write the policy files of a scenario")
    scenario_options(build)
    build.add_argument("--out", default="policies", help="output directory")
    build.set_defaults(run=_policy_build)
    inspect = policy.add_parser("inspect", help="print a policy file's header")
    inspect.add_argument("file")
    inspect.set_defaults(run=_policy_inspect)

    emu = commands.add_parser(
        "emulate", help="emulated drifters against a running server (REST, DN1 telemetry)"
    )
    emu.add_argument("--url", default="http://127.0.0.1:8000", help="the server")
    emu.add_argument(
        "--token",
        default=os.environ.get("DRIFTNAV_TOKEN"),
        help="operator token with the planner role (default $DRIFTNAV_TOKEN)",
    )
    emu.add_argument("--mission", default="demo", help="mission name or id (default demo)")
    emu.add_argument("--drifters", type=int, default=30)
    emu.add_argument(
        "--side-branch", type=int, default=10, help="drifters on path choice 'side', rest 'main'"
    )
    emu.add_argument(
        "--assign", action="append", metavar="NAME=COUNT",
        help="drifters per path choice, repeatable (instead of --drifters/--side-branch)",
    )  # fmt: skip
    emu.add_argument("--speedup", type=float, default=10.0, help="emulated s per wall s")
    emu.add_argument("--fix-interval", type=float, default=2.0, help="emulated s between fixes")
    emu.add_argument("--seed", type=int, default=0)
    emu.add_argument(
        "--duration", type=float, default=7200.0, help="longest run, emulated s (default 7200)"
    )
    emu.add_argument("--prefix", default="emu-", help="drifter names: PREFIX001, PREFIX002, …")
    emu.add_argument(
        "--start", help="emulated start, ISO 8601 with offset (default: the latest that keeps "
        "fix times in the past)",
    )  # fmt: skip
    emu.add_argument("--disturbance", default="constant", choices=("constant", "gusty", "worst"))
    emu.add_argument("--post-interval", type=float, default=1.0, help="wall s between posts")
    emu.add_argument(
        "--sync-interval", type=float, default=1800.0, help="emulated s between policy re-syncs"
    )
    emu.add_argument(
        "--flush-timeout", type=float, default=120.0, help="wall s to drain outboxes at the end"
    )
    emu.add_argument("--json", action="store_true", help="print the summary as JSON")
    emu.set_defaults(run=_emulate)

    serve = commands.add_parser("serve", help="run the web service (migrates the database)")
    serve.add_argument("--host", help="bind address (DRIFTNAV_HOST, default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (DRIFTNAV_PORT, default 8000)")
    serve.add_argument(
        "--local-admin", action="store_true", help="make or reuse a local admin token, print it"
    )
    serve.set_defaults(run=_serve)
    api = commands.add_parser("openapi", help="print the API's OpenAPI schema as JSON")
    api.add_argument("--output", help="write it to this file instead (frontend/openapi.json)")
    api.set_defaults(run=_openapi)
    db = commands.add_parser("db", help="database").add_subparsers(dest="action", required=True)
    db.add_parser("upgrade", help="run the migrations up to head").set_defaults(run=_db_upgrade)
    token = commands.add_parser("token", help="operator tokens").add_subparsers(
        dest="action", required=True
    )
    create = token.add_parser("create", help="make a token and print it (shown only once)")
    create.add_argument("--role", required=True, choices=("viewer", "planner", "admin"))
    create.add_argument("--name", default="operator", help="who or what it is for")
    create.set_defaults(run=_token_create)

    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (CoreError, KeyError) as error:
        print(f"driftnav: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
