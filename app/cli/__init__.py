"""Command line of driftnav.

``driftnav serve`` runs the web service, ``driftnav db upgrade`` migrates its database,
``driftnav token create`` makes an operator token; ``driftnav simulate`` rolls a fleet out on a
scenario, ``driftnav policy build`` writes its policy files, ``driftnav policy inspect`` prints a
file's header, ``driftnav demo`` solves the analytic reachability cases; ``driftnav emulate``
drives emulated drifters against a running server; ``driftnav openapi`` prints the API schema;
``driftnav compile`` compiles the solvers' kernels ahead of use.
"""

# The package by concern (the docstring above is the command's --help description):
# parser (the argument tree), scenario (the mission, policies and fleet the offline commands
# share), demo, simulate, policy, emulate, compile (their handlers), service (serve, db, token,
# openapi).

from __future__ import annotations

import sys

from app.cli.parser import make_parser
from app.cli.scenario import build_policies
from app.cli.service import openapi_json
from app.core.errors import CoreError

__all__ = ["main", "openapi_json"]

# The builder ``simulate`` and ``policy build`` call, looked up here at each call (``cli._build``)
# so a caller can put another in its place: tests/core/test_demo_fleet.py reuses the demo's
# policies across runs.
_build = build_policies


def main(argv: list[str] | None = None) -> int:
    parser = make_parser(__doc__)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (CoreError, KeyError) as error:
        print(f"driftnav: {error}", file=sys.stderr)
        return 2
