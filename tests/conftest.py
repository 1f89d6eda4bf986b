"""How the suite shares the machine when it runs on several pytest-xdist workers.

``make test`` and ``make test-core`` run ``pytest -n 2 --dist loadgroup --no-loadscope-reorder``.
Every test already has its own resources (a fresh database per test or module, a free port per
server, pytest's per-worker temporary directories, private PostgreSQL and Dask clusters in the
fault tests), so any two may run at the same time, except:

- the tests on the shared Dask scheduler of ``.ci/services`` (one worker process; the
  scale-out test, behind nginx, counts the solves it ran there) and the fault-injection tests
  (they kill Dask workers and schedulers, API servers and a PostgreSQL server mid-work and
  fill a disk, each on a cluster of its own; one after the other, two of them never compete
  for the machine while each waits for its kill to land): group ``serial``;
- the browser tests share one server with the demo solved and one chromium per module, so they
  all go to one worker (group ``ui``);
- a module whose module-scoped fixture is costly (a served demo with its eight solves, a
  schemathesis world, the demo's or the oxbow's policies for several fleet rollouts) keeps its tests on one worker, so the fixture is built once (one group
  per module, and per database where the fixture is parametrized by it).

Two workers on two cores would each run the level-set solver's parallel kernels on two
threads, four threads on two cores that wait for each other at every step's barrier. So each
worker of a parallel run keeps numba to one thread (``tests/core/test_reach_levelset.py``
still compares one and two threads), and the processes the tests start (servers and their
solver workers) inherit ``OMP_WAIT_POLICY=PASSIVE``: a thread that waits at a barrier sleeps
instead of spinning on a core another process needs. Measured on ``tests/core`` (quiet, warm
kernel cache): 3:27–4:00 wall and 6.6–7.6 min of CPU in three runs without, 3:15 and 3:26
wall and 6.3 and 6.6 min with.

The hook also reorders the modules (and groups) so the longest start first
(longest-processing-time first: the two workers end close together). The weights are rough
seconds per test measured on this 2-core machine; a test missing from the table weighs 0 and
its module keeps its collection order after the weighed ones. The tests of a module stay
together and in their order, so a worker runs them one after the other and builds the
module's fixtures once. A plain ``pytest`` run (no workers) is left exactly as collected.
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict

import numba
import pytest
from _pytest.nodeid import NodeId
from schemathesis.pytest.plugin import SchemathesisFunction

# Node-id prefixes -> group. The longest matching prefix wins.
GROUPS = {
    "tests/web/test_job_queue.py::test_demo_solves_on_dask": "serial",
    "tests/deploy/test_scale_out.py": "serial",
    "tests/faults/": "serial",
    "tests/ui/": "ui",
    "tests/web/test_planner_api.py": "module",
    "tests/fuzz/test_api_schema.py": "module",
    "tests/e2e/test_emulated_fleet.py": "module",
    "tests/core/test_planner.py": "module",
    "tests/core/test_demo_fleet.py": "module",
    "tests/core/test_bend_scenario.py": "module",
}

# Node-id prefixes -> rough seconds of one test (the longest matching prefix wins), for the
# order in which the work is handed out: the slowest first.
WEIGHTS = {
    "tests/faults/test_dask_faults.py::test_the_scheduler_killed": 200,
    "tests/faults/test_dask_faults.py::test_a_worker_killed": 190,
    "tests/faults/test_api_killed.py::test_a_server_killed_while_policies": 100,
    "tests/faults/test_database_outage.py": 30,
    "tests/faults/": 12,
    "tests/core/test_demo_fleet.py::test_the_issue_s_stress_run": 120,
    "tests/core/test_demo_fleet.py::test_the_default_fleet_has_a_margin": 90,
    "tests/core/test_demo_fleet.py": 15,
    "tests/core/test_certificate.py::test_certified_values_stand_on_random_rivers": 87,
    "tests/core/test_certificate.py::test_the_oxbow_is_certified": 80,
    "tests/core/test_certificate.py::test_the_demo_at_2_m": 60,
    "tests/core/test_certificate.py::test_every_demo_policy": 30,
    "tests/core/test_bend_scenario.py::test_the_cli_runs_the_oxbow": 78,
    "tests/core/test_bend_scenario.py": 8,
    "tests/core/test_simulate_stress.py::test_robustness_margin_brackets": 40,
    "tests/core/test_simulate_stress.py::test_the_margin_keeps": 22,
    "tests/core/test_simulate_stress.py": 2,
    "tests/core/test_simulate.py": 6,
    "tests/core/test_planner.py": 3,
    "tests/deploy/test_scale_out.py": 80,
    "tests/e2e/test_emulated_fleet.py::test_thirty_drifters": 110,
    "tests/e2e/test_emulated_fleet.py::test_fixes_buffered": 27,
    "tests/e2e/test_serve_hardening.py": 10,
    "tests/ui/": 6,
    "tests/fuzz/test_api_schema.py": 2,
    "tests/web/test_job_queue.py::test_killed_worker_job_is_rerun": 52,
    "tests/web/test_job_queue.py": 20,
    "tests/web/test_serve.py": 30,
    "tests/web/test_planner_api.py": 3,
    "tests/web/": 2,
}


def _longest_prefix(table: dict[str, object], nodeid: str):
    best = max((p for p in table if nodeid.startswith(p)), key=len, default=None)
    return None if best is None else table[best]


def _group(item: pytest.Item) -> str | None:
    kind = _longest_prefix(GROUPS, item.nodeid)
    if kind != "module":
        return kind
    # The database a module fixture is parametrized by (solved_demo) splits the module.
    module = item.nodeid.split("::", 1)[0]
    params = getattr(getattr(item, "callspec", None), "params", {})
    databases = sorted({v for v in params.values() if v in ("sqlite", "postgresql")})
    return "-".join([module, *databases])


def _name_each_operation(items: list[pytest.Item]) -> None:
    """Give each schemathesis operation test a node id of its own, and fail on any id still
    shared: xdist schedules by node id, so items sharing one would run once.

    schemathesis names its items ``test_api[GET /api/v1/…]`` but leaves every one the node id
    ``…::test_api`` (the parallel run ran one of 56). pytest (9) keeps the id in the private
    ``_id``; no public way sets it."""
    for item in items:
        if isinstance(item, SchemathesisFunction) and not item.nodeid.endswith("]"):
            item._id = NodeId.parse(item.nodeid.rsplit("::", 1)[0] + "::" + item.name)
    shared = [nodeid for nodeid, n in Counter(i.nodeid for i in items).items() if n > 1]
    if shared:
        raise pytest.UsageError(f"tests share a node id, xdist would run one of each: {shared}")


def pytest_configure(config: pytest.Config) -> None:
    workers = getattr(config, "workerinput", {}).get("workercount", 1)
    if workers > 1:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        numba.set_num_threads(1)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    _name_each_operation(items)
    if not hasattr(config, "workerinput"):  # not an xdist worker: nothing to share
        return
    units: dict[str, list[pytest.Item]] = defaultdict(list)
    for item in items:
        group = _group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
        units[group or item.nodeid.split("::", 1)[0]].append(item)
    weight = {
        key: sum(_longest_prefix(WEIGHTS, i.nodeid) or 0 for i in unit)
        for key, unit in units.items()
    }
    # Stable: equal weights keep their collection order, and every worker computes this same
    # order (xdist checks that they collected the same list).
    ordered = sorted(units, key=lambda key: -weight[key])
    items[:] = [item for key in ordered for item in units[key]]
