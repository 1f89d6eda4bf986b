"""The ``driftnav`` command's argument tree: every subcommand, its options and the handler it
runs (``args.run``)."""

from __future__ import annotations

import argparse
import os

from app.cli.compile import run_compile
from app.cli.demo import run_demo
from app.cli.emulate import run_emulate
from app.cli.policy import run_policy_build, run_policy_inspect
from app.cli.service import run_db_upgrade, run_openapi, run_serve, run_token_create
from app.cli.simulate import run_simulate
from app.core.reach import DEFAULT_METHOD


def make_parser(description: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="driftnav", description=description)
    commands = parser.add_subparsers(dest="command", required=True)

    compile_ = commands.add_parser(
        "compile", help="compile the solvers' kernels into numba's cache ahead of use"
    )
    compile_.set_defaults(run=run_compile)

    demo = commands.add_parser("demo", help="solve the analytic reachability cases")
    demo.add_argument("--size", type=int, default=201, help="cells per side (default 201)")
    demo.set_defaults(run=run_demo)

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
    sim.set_defaults(run=run_simulate)

    policy = commands.add_parser("policy", help="policy files").add_subparsers(
        dest="action", required=True
    )
    build = policy.add_parser("build", help="write the policy files of a scenario")
    scenario_options(build)
    build.add_argument("--out", default="policies", help="output directory")
    build.set_defaults(run=run_policy_build)
    inspect = policy.add_parser("inspect", help="print a policy file's header")
    inspect.add_argument("file")
    inspect.set_defaults(run=run_policy_inspect)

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
    emu.set_defaults(run=run_emulate)

    serve = commands.add_parser("serve", help="run the web service (migrates the database)")
    serve.add_argument("--host", help="bind address (DRIFTNAV_HOST, default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (DRIFTNAV_PORT, default 8000)")
    serve.add_argument(
        "--local-admin", action="store_true", help="make or reuse a local admin token, print it"
    )
    serve.set_defaults(run=run_serve)
    api = commands.add_parser("openapi", help="print the API's OpenAPI schema as JSON")
    api.add_argument("--output", help="write it to this file instead (frontend/openapi.json)")
    api.set_defaults(run=run_openapi)
    db = commands.add_parser("db", help="database").add_subparsers(dest="action", required=True)
    db.add_parser("upgrade", help="run the migrations up to head").set_defaults(run=run_db_upgrade)
    token = commands.add_parser("token", help="operator tokens").add_subparsers(
        dest="action", required=True
    )
    create = token.add_parser("create", help="make a token and print it (shown only once)")
    create.add_argument("--role", required=True, choices=("viewer", "planner", "admin"))
    create.add_argument("--name", default="operator", help="who or what it is for")
    create.set_defaults(run=run_token_create)
    return parser
