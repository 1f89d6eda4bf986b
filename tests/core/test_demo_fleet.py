"""The demo fork does what the paper's field test did (issue 3, 'what it must show').

30 drifters, 10 assigned to the side branch (Georgiana Slough) and 20 to the main branch, with a
disturbance up to b̄: at least 29 reach their branch, none beaches, motors mostly off; the
passive baseline under the same wind and seeds sends far fewer down the side branch and beaches
some. Run through the CLI, as an operator would.
"""

import datetime as dt
import json

import pytest

from app import cli
from app.cli import main
from app.core.mission import Mission
from app.core.planner import fleet_config, simulate_mission, through_tide_start, tide_current
from app.core.policy import build_policy
from app.core.scenarios import DEMO

NOW = dt.datetime(2026, 12, 20, tzinfo=dt.UTC)


@pytest.fixture(scope="module", autouse=True)
def policies_built_once():
    """Each ``simulate`` call builds its window's policies (the costly solves); the demo's are
    the same on every call, so the CLI's builder is asked once per mission grid, window and
    method in this module and later calls get what it built. Everything else the CLI does, from
    the scenario to the JSON, still runs on every call."""
    build, built = cli._build, {}

    def build_once(mission, window, method):
        g = mission.grid
        key = (mission.name, g.epsg, g.x0, g.y0, g.dx, g.dy, g.nx, g.ny, window.name, method)
        if key not in built:
            built[key] = build(mission, window, method)
        return built[key]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(cli, "_build", build_once)
        yield


def simulate(capsys, *args):
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "demo",
                "--drifters",
                "30",
                "--side-branch",
                "10",
                "--json",
                *args,
            ]
        )
        == 0
    )
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("disturbance", ["constant", "gusty", "worst"])
def test_controlled_fleet_takes_its_branches_and_passive_does_not(capsys, disturbance):
    # The margin bisects the worst-case wind whatever the disturbance: computed once, below.
    result = simulate(capsys, "--disturbance", disturbance, "--no-margin")
    assert {"drifters", "reached_assigned", "beached", "motors_off_fraction", "passive"} <= set(
        result
    )
    assert result["robustness_margin_m_s"] is None and result["robustness"] is None
    assert result["options"] == {
        "wind_speed_m_s": 0.1, "design_b_max_m_s": 0.1, "current_error": 0.0,
        "gps_sigma_m": 2.0, "control_period_s": 2.0, "actuator_response_s": 0.0,
    }  # fmt: skip
    assert result["drifters"] == 30
    assert result["reached_assigned"] >= 29
    assert result["beached"] == 0
    assert result["motors_off_fraction"] > 0.5
    per_path = result["details"]["controlled"]["per_path"]
    assert per_path["side"]["reached_assigned"] >= 9
    passive = result["passive"]
    assert passive["motors_off_fraction"] == 1.0
    assert result["details"]["passive"]["branches"].get("side", 0) < 10
    assert passive["beached"] > 0


def test_the_default_fleet_has_a_margin_above_its_design_wind(capsys):
    """With default options (the design conditions) the worst-case wind bisection finds a
    margin of at least what the design folds in, b̄ + δ (0.1 + 0.05 m/s), and below the
    drifter's own ā (0.45 m/s); a rollout at the reported margin beaches none."""
    result = simulate(capsys, "--disturbance", "worst")
    margin = result["robustness_margin_m_s"]
    robustness = result["robustness"]
    assert robustness["margin_m_s"] == margin
    assert 0.15 <= margin < 0.45
    assert 0 < robustness["beached_above_m_s"] - margin <= robustness["tolerance_m_s"] == 0.005
    assert not robustness["capped"] and not robustness["beached_without_wind"]
    assert robustness["rollouts"] == len(robustness["probes"]) <= 9
    again = simulate(capsys, "--disturbance", "worst", "--wind-speed", str(margin), "--no-margin")
    assert again["beached"] == 0 and again["options"]["wind_speed_m_s"] == margin


STRESS = ("--disturbance", "worst", "--wind-speed", "0.15", "--current-error", "0.2",
          "--gps-sigma", "5", "--control-period", "10", "--through-tide")  # fmt: skip


def test_the_issue_s_stress_run_passes_through_the_cli(capsys):
    """The issue's stress form (wind half again b̄, the true current 20 % off the model and
    following the tide, a policy switch on the way, noisy and slow fixes): at least 29 of 30
    reach their branch, none beaches, and the margin is reported and covers the wind it ran
    in. Seeds 1 and 2 are checked below."""
    result = simulate(capsys, *STRESS, "--seed", "0")
    assert result["options"] == {
        "wind_speed_m_s": 0.15, "design_b_max_m_s": 0.1, "current_error": 0.2,
        "gps_sigma_m": 5.0, "control_period_s": 10.0, "actuator_response_s": 0.0,
    }  # fmt: skip
    assert result["drifters"] == 30
    assert result["reached_assigned"] >= 29 and result["beached"] == 0
    assert result["details"]["controlled"]["per_path"]["side"]["reached_assigned"] >= 9
    assert result["through_tide"]["switches"] > 0
    assert 0 < result["motors_off_fraction"] < 1
    assert result["robustness_margin_m_s"] >= 0.15
    assert result["passive"]["beached"] == 30  # 1.5 b̄ toward the banks, no motors


@pytest.fixture(scope="module")
def every_window():
    """Every window's policies of the demo and its current through the tide, built once."""
    mission = Mission.from_scenario(DEMO)
    window = mission.windows[0]
    files = {
        name: [build_policy(mission, w, choice, created=NOW).encode() for w in mission.windows]
        for name, choice in mission.path_choices.items()
    }
    return mission, window, files, tide_current(mission, through_tide_start(mission, window))


@pytest.mark.parametrize("seed", [1, 2])
def test_the_stress_run_passes_on_other_seeds(every_window, seed):
    mission, window, files, tide = every_window
    config = fleet_config(
        mission, mission.launch, DEMO.assignments, seed=seed, duration_s=7200.0,
        disturbance="worst", wind_speed=0.15, current_error=0.2, gps_sigma=5.0,
        control_period=10.0, through_tide=True,
    )  # fmt: skip
    result = simulate_mission(mission, window, files, config, tide=tide).metrics()
    assert result["drifters"] == 30 and result["policy_switches"]["count"] > 0
    assert result["reached_assigned"] >= 29 and result["beached"] == 0


@pytest.mark.parametrize(
    ("option", "value", "words"),
    [
        ("--wind-speed", "-0.1", "wind speed"),
        ("--wind-speed", "nan", "wind speed"),
        ("--current-error", "2", "current_error"),
        ("--gps-sigma", "inf", "gps_sigma"),
        ("--control-period", "0", "control period"),
        ("--actuator-response", "-1", "actuator_response"),
    ],
)
def test_bad_stress_options_are_named(capsys, option, value, words):
    args = ["simulate", "--drifters", "2", "--side-branch", "1", option, value]
    assert main(args) == 2
    assert words in capsys.readouterr().err


def test_human_table_and_bad_arguments(capsys):
    assert main(["simulate", "--drifters", "4", "--side-branch", "2", "--no-margin"]) == 0
    out = capsys.readouterr().out
    assert "controlled" in out and "passive" in out and "motors_off_fraction" in out
    assert "wind 0.1 m/s (design 0.1)" in out and "robustness margin" not in out
    with pytest.raises(SystemExit):
        main(["simulate", "--drifters", "4", "--side-branch", "9"])
    assert main(["simulate", "--scenario", "nowhere"]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_policy_build_and_inspect(tmp_path, capsys):
    assert main(["policy", "build", "--out", str(tmp_path), "--window", "ebb"]) == 0
    files = sorted(p.name for p in tmp_path.glob("*.dnp"))
    assert files == ["demo-ebb-main.dnp", "demo-ebb-side.dnp"]
    capsys.readouterr()
    assert main(["policy", "inspect", str(tmp_path / "demo-ebb-side.dnp")]) == 0
    header = json.loads(capsys.readouterr().out)
    assert header["path_choice"] == "side" and header["window"] == "ebb"
    assert header["grid"]["epsg"] == 32610
    certificate = header["report"]["certificate"]
    assert certificate["cells_checked"] > 1000 and certificate["violations_before_repair"] == 0
    assert header["report"]["id"] == header["id"]
    # A report that is not this file's, or none, is said so rather than shown.
    main_report = tmp_path / "demo-ebb-main.report.json"
    main_report.replace(tmp_path / "demo-ebb-side.report.json")
    assert main(["policy", "inspect", str(tmp_path / "demo-ebb-side.dnp")]) == 0
    assert "report of another file" in json.loads(capsys.readouterr().out)["report"]
    (tmp_path / "demo-ebb-side.report.json").write_text("{not json")
    assert main(["policy", "inspect", str(tmp_path / "demo-ebb-side.dnp")]) == 0
    assert "not valid JSON" in json.loads(capsys.readouterr().out)["report"]
    (tmp_path / "demo-ebb-side.report.json").unlink()
    assert main(["policy", "inspect", str(tmp_path / "demo-ebb-side.dnp")]) == 0
    assert "certificate is unknown" in json.loads(capsys.readouterr().out)["report"]
    assert (
        json.loads((tmp_path / "demo-ebb-side.geojson").read_text())["type"] == "FeatureCollection"
    )
    broken = tmp_path / "broken.dnp"
    broken.write_bytes((tmp_path / "demo-ebb-side.dnp").read_bytes()[:100])
    assert main(["policy", "inspect", str(broken)]) == 2
    huge = tmp_path / "huge.dnp"
    with huge.open("wb") as f:
        f.truncate(200 * 2**20)  # sparse: no disk used
    assert main(["policy", "inspect", str(huge)]) == 2
    assert "larger than any v1 policy file" in capsys.readouterr().err
