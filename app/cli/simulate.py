"""``driftnav simulate``: a fleet rolled out on a scenario, controlled and passive, with its
robustness margin."""

from __future__ import annotations

import argparse
import json

from app.cli.scenario import fleet_assignments, load_mission

METRIC_KEYS = ("drifters", "reached_assigned", "beached", "motors_off_fraction")


def run_simulate(args: argparse.Namespace) -> int:
    """Build the policies of one window, roll the fleet out controlled and passive, and
    bisect the worst-case wind speed for its robustness margin (unless ``--no-margin``)."""
    from app import cli  # its _build, looked up at each call: see app/cli/__init__.py
    from app.core.errors import InvalidInput
    from app.core.planner import (
        fleet_config,
        mission_margin,
        simulate_mission,
        through_tide_start,
        through_tide_summary,
        tide_current,
    )

    assignments = fleet_assignments(args)
    mission = load_mission(args)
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
        policies = cli._build(mission, window, args.method)
        files = {name: p.encode() for name, p in policies.items()}
        feasibility = {name: p.report() for name, p in policies.items()}
    else:  # every window's policies: each drifter selects among them by its clock
        built = {w.name: cli._build(mission, w, args.method) for w in mission.windows}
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
