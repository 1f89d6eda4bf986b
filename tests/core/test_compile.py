"""``driftnav compile`` leaves nothing for a later process to compile: after it, a fresh
process solves the demo at its shipped resolution with both solvers, certificate included,
and every compiled kernel it ran came from numba's cache (none compiled there)."""

import subprocess
import sys

from app.cli import main

FRESH_PROCESS = """
import datetime as dt
import importlib

from numba.core.registry import CPUDispatcher

from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.scenarios import DEMO

mission = Mission.from_scenario(DEMO, resolution=4.0)
window, choice = mission.window("ebb"), mission.path_choices["side"]
for method in ("levelset", "fast"):
    build_policy(mission, window, choice, created=dt.datetime.now(dt.UTC), method=method)
used, compiled = 0, []
for name in ("app.core.reach._levelset_kernel", "app.core.reach._fast_kernel",
             "app.core.certificate", "app.core.geometry.raster"):
    for attr, kernel in vars(importlib.import_module(name)).items():
        if isinstance(kernel, CPUDispatcher) and kernel.signatures:
            used += 1
            compiled += [f"{name}.{attr}"] * sum(kernel.stats.cache_misses.values())
print(used, compiled)
"""


def test_compile_leaves_no_kernel_for_a_later_process_to_compile(capsys):
    """Run on numba's shared cache (a cache of its own would compile everything again, about
    two minutes of CPU), so a kernel cached by an earlier test would hide one the warm-up
    misses; checked once by hand on an empty cache (``docs/operations.md``)."""
    assert main(["compile"]) == 0
    assert [line.split(":")[0] for line in capsys.readouterr().out.splitlines()] == [
        "levelset",
        "fast",
    ]
    fresh = subprocess.run(
        [sys.executable, "-c", FRESH_PROCESS], capture_output=True, text=True, check=True
    )
    used, compiled = fresh.stdout.split(" ", 1)
    assert int(used) >= 5
    assert compiled.strip() == "[]", f"compiled in the fresh process: {compiled}"
