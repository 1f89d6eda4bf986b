"""End to end: the drifter emulator's fleet against a real ``driftnav serve --local-admin``.

A uvicorn subprocess on SQLite (temporary data directory, free loopback port) seeds and solves
the demo; the emulator drives 30 drifters (10 on the side branch) through the fork over REST.
The fleet summary must then show the split as assigned, no beaching, and exactly the fixes
the server acknowledged. A second run loses the server in the middle (killed, restarted on
the same data) and must still get every fix stored exactly once.

The emulated run is deterministic (seeded, fixed start time of day), so what the server
derives from it is too. The first tests check the emulator's own rules without a server.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from datetime import UTC, datetime

import numpy as np
import pytest

from app.cli import main
from app.core.flow.tide import T_M2, parse_epoch
from app.core.grid import Grid
from app.core.scenarios import DEMO
from app.core.simulate import FleetConfig, disturbance, in_mask, rk4_step
from app.core.spec import scenario_spec
from app.emulator import EmulatorError, EmulatorOptions, emulate, latest_start
from app.emulator.client import parse_reply
from app.emulator.fleet import Tide, launch_line, mission_from_api, upstream_launch
from tests.support.serverproc import BackgroundFleet, Server

# -- the emulator's rules, no server ------------------------------------------------------


@pytest.fixture(scope="module")
def demo_spec():
    spec = scenario_spec(DEMO)
    regions = spec["mission"]["regions"]
    return spec["mission"], regions, spec["choices"], spec["windows"]


@pytest.mark.parametrize("speedup", [0.5, 1.0, 10.0, 300.0])
def test_the_emulated_clock_never_runs_ahead_of_the_wall_clock(speedup):
    now, duration = 1.7e9, 5400.0
    start = latest_start(now, duration, speedup)
    for wall in (0.0, 1.0, duration / speedup / 2, duration / speedup):
        emulated = start + speedup * wall  # at most `duration` emulated seconds in
        assert emulated <= now + wall + 1e-6
    if speedup >= 1:  # as late as allowed: a full run's last fix is the wall clock then
        assert start + duration == pytest.approx(now + duration / speedup)
    else:  # emulated time runs slower: start now
        assert start == now


def test_a_flow_file_window_is_refused_naming_it(demo_spec):
    mission, regions, choices, windows = demo_spec
    filed = [{**windows[0], "flow": {"kind": "file", "format": "csv", "sha256": "ab" * 32}}]
    with pytest.raises(EmulatorError, match=r"'ebb'.*synthetic currents only"):
        mission_from_api(mission, regions, choices, filed)
    mixed = [
        {**windows[0], "validity": {"kind": "tidal_phase", "start": 0.0, "end": 90.0}},
        {**windows[1], "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0}},
    ]
    with pytest.raises(EmulatorError, match="all must be time_of_day or all tidal_phase"):
        mission_from_api(mission, regions, choices, mixed)


def test_launch_lines_scenario_and_upstream(demo_spec):
    mission = mission_from_api(*demo_spec)
    window = mission.windows[0]
    line, source = launch_line(mission, window)
    assert source == "scenario"
    (xa, ya), (xb, yb) = line
    assert (xb - xa, yb - ya) == pytest.approx((120.0, 0.0), abs=0.5)  # DEMO: 120 m across
    # The upstream line of the same river: across the northern (inflow) edge, 5 % of the
    # 1550 m reach inside it, over the middle half of the 180 m channel less its bank bands.
    (ua, va), (ub, vb) = upstream_launch(mission, window)
    north = mission.reach[3]
    assert va == vb and north - va == pytest.approx(0.05 * 1550.0, abs=mission.grid.dy)
    centre = float(mission.grid.from_lonlat(-121.52, 38.24)[0])  # the junction's easting
    assert (ua - centre, ub - centre) == pytest.approx((-41.0, 41.0), abs=2 * mission.grid.dx)
    renamed = mission_from_api({**demo_spec[0], "name": "not-a-scenario"}, *demo_spec[1:])
    assert launch_line(renamed, renamed.windows[0]) == (((ua, va), (ub, vb)), "upstream")


def test_the_telemetry_reply_is_read_strictly():
    reply = parse_reply("OK 2 1 1\n3 line 4: bad checksum\n", 4)
    assert (reply.accepted, reply.duplicate, reply.rejected) == (2, 1, {3: "line 4: bad checksum"})
    for text in ("", "ERR", "OK 1 1", "OK 1 0 0 extra", "OK x 0 0", "OK 2 0 1\n", "OK 1 0 0"):
        with pytest.raises(EmulatorError):
            parse_reply(text, 3)


def test_options_are_checked():
    base = {"url": "http://x", "token": "t", "mission": "demo", "assignments": {"main": 1}}
    for bad in ({"speedup": 0}, {"speedup": float("nan")}, {"fix_interval": 0.0005},
                {"assignments": {}}, {"assignments": {"main": -1}}, {"prefix": "x" * 62},
                {"start": datetime(2024, 1, 1)}, {"disturbance": "storm"}):  # fmt: skip
        with pytest.raises(EmulatorError):
            EmulatorOptions(**{**base, **bad})


def test_the_emulator_is_a_client_of_the_service_not_part_of_it():
    layers = ("fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "psycopg", "dask")
    code = (
        "import sys, app.emulator, app.cli; print(sorted(m for m in sys.modules if "
        f"m.split('.')[0] in {layers!r} or m.startswith(('app.api', 'app.db', 'app.services', "
        "'app.jobs'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_simulators_step_pieces_move_and_look_up_as_documented():
    grid = Grid(x0=0.0, y0=0.0, dx=4.0, dy=4.0, nx=50, ny=40, epsg=32610)
    u, v = np.full(grid.shape, 0.3), np.full(grid.shape, -0.1)
    config = FleetConfig({"main": 2}, ((0.0, 0.0), (1.0, 0.0)), a_max=0.45, b_max=0.0)
    calm = disturbance(config, grid, np.zeros(grid.shape, bool), 2, np.random.default_rng(0))
    pos = np.array([[40.0, 80.0], [195.5, 80.0]])
    thrust = np.array([[0.1, 0.0], [0.1, 0.0]])
    moved = rk4_step(grid, u, v, pos, thrust, calm, 0.0, 2.0)
    assert moved[0] == pytest.approx([40.8, 79.8], abs=1e-12)  # uniform current: exact
    assert np.isnan(moved[1]).all()  # 196.3 m is past the last cell centre, 196 m
    mask = np.zeros(grid.shape, bool)
    mask[20, 10] = True  # the cell centred on (40, 80)
    near = np.array([[41.9, 78.1], [42.1, 80.0], [np.nan, 80.0], [-1e6, 80.0]])
    assert in_mask(grid, mask, near).tolist() == [True, False, False, False]


# -- against a real server ----------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("e2e") / "data")
    server.start()
    try:
        server.wait_for_demo()
        yield server
    finally:
        server.stop()


def _demo_id(server: Server) -> int:
    return next(m["id"] for m in server.get("/missions") if m["name"] == "demo")


def _stored(server: Server, drifter_id: int) -> list[tuple[str, int]]:
    return [(f["t"], f["seq"]) for f in server.get(f"/drifters/{drifter_id}/fixes", limit=100_000)]


def _derived(server: Server, mission_id: int, prefix: str, deadline_s: float = 240.0):
    """The fleet summary of ``prefix``'s drifters once events are derived from all their
    fixes: every fix is old, so each derivation leaves one ``stale`` event at the drifter's
    newest fix, and the newest fix's is there only after the last derivation."""
    deadline = time.monotonic() + deadline_s
    while True:
        fleet = [d for d in server.get("/fleet", mission_id=mission_id)
                 if d["name"].startswith(prefix)]  # fmt: skip
        stale = {e["drifter_id"]: e["t"] for e in server.get("/events", kind="stale", limit=10_000)}
        behind = [d["name"] for d in fleet if stale.get(d["drifter_id"]) != d["last_fix"]["t"]]
        if not behind:
            return fleet
        assert time.monotonic() < deadline, f"events not derived for {behind}"
        time.sleep(0.5)


def test_thirty_drifters_take_the_branches_they_were_assigned(server):
    # At tidal phase 330° of the demo's reference (a cycle or two in the past): the ebb window
    # (315°–45°, 3.1 h) all the way down; deterministic but for the cycle.
    epoch = parse_epoch(DEMO.tidal_epoch)
    cycles = math.floor((time.time() - epoch) / T_M2) - 1
    start = datetime.fromtimestamp(epoch + (cycles - 30 / 360) * T_M2, UTC)
    options = EmulatorOptions(
        url=server.url, token=server.token, mission="demo", assignments={"main": 20, "side": 10},
        speedup=300.0, fix_interval=2.0, seed=0, prefix="e2e-", start=start, sync_interval=1200.0,
    )  # fmt: skip
    report = emulate(options, log=lambda _: None)

    summary = report.summary()
    assert report.launch == "scenario"
    assert summary["branches"] == {
        "main": {"assigned": 20, "reached": 20, "beached": 0, "exited": 20},
        "side": {"assigned": 10, "reached": 10, "beached": 0, "exited": 10},
    }
    fixes = summary["fixes"]
    assert fixes["rejected"] == fixes["unsent"] == 0
    assert fixes["acknowledged"] == fixes["recorded"] > 30 * 1000
    assert summary["downloads"] == 30 * 4  # each drifter fetched its four windows' files once
    assert summary["not_modified"] >= 30 * 4  # and re-synced them with If-None-Match: 304

    fleet = _derived(server, _demo_id(server), "e2e-")
    outcome = {d.name: d for d in report.drifters}
    assert sorted(d["name"] for d in fleet) == sorted(outcome)
    assert sum(d["path_choice"] == "side" for d in fleet) == 10
    for drifter in fleet:
        mine = outcome[drifter["name"]]
        assert drifter["path_choice"] == mine.path_choice
        assert drifter["branch_reached"] == drifter["path_choice"], drifter
        # The server replays each track against the drifter's manifest: no beaching, and the
        # emulator ran the served policies (no mismatch) with the reference controller's
        # every decision (no mode disagreement), on its own branch.
        wrong = {"beached", "policy_mismatch", "mode_disagreement", "wrong_branch"}
        assert not wrong & set(drifter["alerts"]), drifter
        stored = _stored(server, drifter["drifter_id"])
        assert drifter["fixes"] == len(stored) == len(set(stored)) == mine.acknowledged


def test_the_command_line_reruns_on_the_same_names_and_says_what_is_wrong(server, capsys):
    run = ["emulate", "--url", server.url, "--token", server.token, "--assign", "side=1",
           "--speedup", "100", "--duration", "60", "--prefix", "cli-", "--json"]  # fmt: skip
    for _ in range(2):  # the second run finds the name taken (409) and re-keys the drifter
        assert main(run) == 0
        fixes = json.loads(capsys.readouterr().out)["fixes"]
        assert fixes["acknowledged"] == fixes["recorded"] == 31  # t = 0, 2, …, 60 s
    assert [d["name"] for d in server.get("/drifters") if d["name"].startswith("cli-")] == [
        "cli-001"
    ]
    assert main([*run, "--mission", "atlantis"]) == 2
    assert "no mission 'atlantis'; it has ['demo']" in capsys.readouterr().err
    assert main(["emulate", "--url", server.url, "--token", "dn_not_a_token"]) == 2
    assert "operator token was refused" in capsys.readouterr().err
    assert main(["emulate", "--token", "x", "--drifters", "5", "--side-branch", "6"]) == 2
    assert "--side-branch must be between 0 and --drifters" in capsys.readouterr().err


def test_fixes_buffered_through_a_server_outage_are_stored_exactly_once(server):
    # The default clock (the latest start that keeps fix times in the past) this time. At
    # 100× the fleet is in the reach for about 15 s of wall time, so on a loaded machine it is
    # still posting when the server goes down (at 200× it had sometimes finished).
    options = EmulatorOptions(
        url=server.url, token=server.token, mission="demo", assignments={"main": 4, "side": 2},
        speedup=100.0, fix_interval=2.0, seed=1, duration=2400.0, prefix="outage-",
        post_interval=0.5,
    )  # fmt: skip
    emulator = BackgroundFleet(options)
    emulator.start()
    mission_id = _demo_id(server)
    deadline = time.monotonic() + 60
    while not any(d["fixes"] for d in server.get("/fleet", mission_id=mission_id)
                  if d["name"].startswith("outage-")):  # fmt: skip
        assert time.monotonic() < deadline and emulator.is_alive(), emulator.error
        time.sleep(0.2)
    server.kill()  # mid-run, with posts in flight
    time.sleep(3.0)
    server.start()  # same data directory and port
    report = emulator.report()

    assert report.complete
    assert sum(d.failed_posts for d in report.drifters) > 0, "the outage was not noticed"
    assert report.end <= datetime.now(UTC)
    for drifter in report.drifters:
        assert drifter.rejected == 0
        stored = _stored(server, drifter.id)
        assert len(stored) == len(set(stored)) == drifter.recorded == drifter.acknowledged
        assert sorted(seq for _, seq in stored) == list(range(drifter.recorded))


def test_the_emulated_current_follows_the_tide(demo_spec):
    """The demo's windows are tidal-phase windows of one synthetic flow: the emulated drifters
    move in ``unit·Q(t)`` (the window's own current at its centre phase), and the window in
    force is the one the drifters select."""
    mission = mission_from_api(*demo_spec)
    tide = Tide(mission)
    assert tide.continuous is not None
    epoch = parse_epoch(DEMO.tidal_epoch)
    ebb = mission.window("ebb")
    at_peak = tide.flow_at(epoch + 3 * T_M2)
    assert at_peak.name == "ebb"
    np.testing.assert_allclose(at_peak.v, ebb.v, rtol=1e-9, atol=1e-12)
    later = epoch + 3 * T_M2 + T_M2 * 60 / 360  # 60°: the `falling` window, 420 m³/s
    flow = tide.flow_at(later)
    assert flow.name == "falling"
    np.testing.assert_allclose(
        flow.v, ebb.v * (360 + 120 * np.cos(np.radians(60))) / 480, rtol=1e-9, atol=1e-12
    )
    # A mission keyed to the time of day keeps each window's steady current.
    mission_json, regions, choices, windows = demo_spec
    by_day = [{**windows[0], "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0}}]
    steady = Tide(mission_from_api(mission_json, regions, choices, by_day))
    assert steady.continuous is None
    assert steady.flow_at(later).v is steady.at(later).v
