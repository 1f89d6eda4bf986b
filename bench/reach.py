"""Reachability benchmark: our MTTR solvers and their peers on the analytic disk cases.

Every measurement runs in a fresh subprocess (``--worker``) so the first call pays what a new
worker process pays (numba JIT or cache load, JAX compilation) and memory is that process's peak
RSS growth, which sees numba and JAX allocations that tracemalloc misses. See bench/README.md.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import re
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import metadata

import _peers
import numpy as np
from scipy import ndimage

from app.core.reach import min_time_to_reach
from app.core.reach.analytic import DiskCase, disk_case

__all__ = ["compare", "main", "measure"]

SIZES = (201, 401, 1001)
CASES = ("still", "weak", "strong")
OURS = ("fast", "levelset-weno5", "levelset-first")
PEERS = ("hj-weno5", "hj-first", "skfmm")
METHODS = OURS + PEERS
BAND = 2  # cells either side of the exact reachable boundary left out of the misclassification
INDICATOR = ("levelset-weno5", "still", 401)  # the ±1 initial-data variant: method, case, size


def compare(T: np.ndarray, case: DiskCase) -> dict[str, float | int]:
    """Errors of ``T`` (s) against the exact MTTR of ``case``.

    Times are compared on the cells outside the target where both are finite: mean and max
    absolute error (s) and the mean error as a percentage of the mean exact time there.
    Reachability (finite or not; NaN counts as unreachable) is compared outside a band of
    ``BAND`` cells around the exact reachable boundary: the cells with a cell of different
    exact reachability in their ``(2·BAND + 1)²`` neighbourhood.
    """
    exact = case.exact
    reach, got = np.isfinite(exact), np.isfinite(T)
    both = reach & got & (exact > 0.0)
    err = np.abs(T[both] - exact[both])
    window = np.ones((2 * BAND + 1,) * 2, dtype=bool)
    band = ndimage.binary_dilation(reach, window) & ndimage.binary_dilation(~reach, window)
    clear = ~band
    return {
        "mae_s": float(err.mean()) if err.size else float("nan"),
        "max_s": float(err.max()) if err.size else float("nan"),
        "err_pct_v": float(100.0 * err.sum() / exact[both].sum()) if err.size else float("nan"),
        "wrongly_reachable": int(np.count_nonzero(clear & ~reach & got)),
        "wrongly_unreachable": int(np.count_nonzero(clear & reach & ~got)),
        "nan_cells": int(np.count_nonzero(np.isnan(T))),
    }


def _solver(method: str, case: DiskCase, target: np.ndarray) -> Callable[[], np.ndarray]:
    if method in OURS:
        name, _, scheme = method.partition("-")
        return lambda: min_time_to_reach(
            target, case.u, case.v, case.speed, case.dx, method=name, scheme=scheme or None
        )
    if method == "skfmm":
        return lambda: _peers.skfmm_mttr(case)
    horizon = _peers.hj_horizon(case)
    return lambda: _peers.hj_mttr(case, method.removeprefix("hj-"), horizon)


def _rss_kib() -> int:
    with open("/proc/self/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


def _peak_kib() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux


def _reset_peak() -> bool:
    """Reset the peak RSS to the current RSS (Linux ``clear_refs``); False if not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def _timed(solve: Callable[[], np.ndarray]) -> tuple[np.ndarray, float, float, bool]:
    """Result, seconds and peak RSS growth (MiB) of one call; False if the peak was not reset.

    The peak is reset first where Linux allows, else one reached while building the inputs
    would hide the solve's.
    """
    gc.collect()
    reset = _reset_peak()
    before = _rss_kib()
    start = time.perf_counter()
    T = solve()
    seconds = time.perf_counter() - start
    return T, seconds, max(_peak_kib() - before, 0) / 1024, reset


def measure(spec: dict) -> dict:
    """Run one measurement in this (fresh) process; ``spec`` as built by :func:`_specs`."""
    case = disk_case(spec["case"], spec["size"])
    target = case.target_sdf
    if spec["target"] == "pm1":
        target = np.where(case.target_sdf <= 0.0, -1.0, 1.0)
    solve = _solver(spec["method"], case, target)
    T, first, mem, _ = _timed(solve)
    result = dict(spec, first_s=first, mem_mib=mem) | compare(T, case)
    del T
    warm, warm_mem = [], []
    while len(warm) < spec["repeat"] and first + sum(warm) < spec["budget"]:
        _, seconds, mem, reset = _timed(solve)
        warm.append(seconds)
        if reset:  # else the first call's peak would mask this one's
            warm_mem.append(mem)
    result["warm_s"] = min(warm) if warm else None
    result["warm_runs"] = len(warm)
    result["warm_mem_mib"] = max(warm_mem) if warm_mem else None
    return result


def _specs(args: argparse.Namespace) -> list[dict]:
    specs = []
    for size in args.sizes:
        for case in args.cases:
            for method in args.methods:
                if method.startswith("hj-") and size > args.hj_max_size:
                    continue
                if method == "skfmm" and case != "still":
                    continue
                targets = ["sdf"]
                if (method, case, size) == INDICATOR and not args.no_indicator:
                    targets.append("pm1")
                for target in targets:
                    specs.append(
                        {"size": size, "case": case, "method": method, "target": target}
                        | {"repeat": args.repeat, "budget": args.budget}
                    )
    return specs


def _run(spec: dict, timeout: float) -> dict:
    """Run ``spec`` in a fresh interpreter; the result, or the spec with an ``error``."""
    # A fixed mmap threshold makes glibc return freed large blocks to the OS, so memory freed
    # while building the inputs is not silently reused (and hidden from the RSS growth).
    env = dict(os.environ, JAX_PLATFORMS="cpu", MALLOC_MMAP_THRESHOLD_="131072")
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(spec)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return dict(spec, error=f"timed out after {timeout:.0f} s")
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit status {done.returncode}"]
        return dict(spec, error=lines[-1])
    return json.loads(done.stdout.strip().splitlines()[-1])


def _ratio(ours: float, peer: float) -> str:
    if not peer > 0:
        return f"{'—':>7}"
    x = ours / peer
    text = f"{x:.1e}" if x >= 1000 or x < 0.01 else f"{x:.3g}"
    return f"{text:>7}"


def _label(r: dict) -> str:
    return r["method"] + (" ±1" if r["target"] == "pm1" else "")


def _num(x: float | None, width: int, fmt: str = ".3g") -> str:
    return f"{'—' if x is None else format(x, fmt):>{width}}"


HEADER = (
    f"{'size':>5} {'case':<6} {'method':<17} {'first s':>8} {'warm s':>8} {'MiB':>7} "
    f"{'warm MiB':>8} {'MAE s':>8} {'max s':>8} {'err %V':>8} {'miss r/u':>9}"
)


def _row(r: dict) -> str:
    head = f"{r['size']:>5} {r['case']:<6} {_label(r):<17}"
    if "error" in r:
        return f"{head} {r['error']}"
    miss = f"{r['wrongly_reachable']}/{r['wrongly_unreachable']}"
    nan = f"  ({r['nan_cells']} NaN)" if r["nan_cells"] else ""
    return (
        f"{head} {_num(r['first_s'], 8, '.3f')} {_num(r['warm_s'], 8, '.3f')} "
        f"{_num(r['mem_mib'], 7, '.0f')} {_num(r['warm_mem_mib'], 8, '.0f')} "
        f"{_num(r['mae_s'], 8)} {_num(r['max_s'], 8)} {_num(r['err_pct_v'], 8)} {miss:>9}{nan}"
    )


def _ratios(results: list[dict]) -> list[str]:
    """One line per (size, case, our method): time, memory and MAE ratios ours/peer."""
    ok = {
        (r["size"], r["case"], r["method"]): r
        for r in results
        if "error" not in r and r["target"] == "sdf"
    }
    peers = [p for p in PEERS if any(k[2] == p for k in ok)]
    if not peers:
        return []
    lines = [
        "",
        "ratios ours/peer: time (warm, or first call where a side has no warm run), "
        "memory (first call), MAE",
        f"{'size':>5} {'case':<6} {'ours':<15}" + "".join(f" | {p:^23}" for p in peers),
        f"{'':>5} {'':<6} {'':<15}"
        + " | {:>7} {:>7} {:>7}".format("time", "mem", "MAE") * len(peers),
    ]
    for (size, case, method), ours in ok.items():
        if method not in OURS:
            continue
        cells = []
        for p in peers:
            peer = ok.get((size, case, p))
            if peer is None:
                cells.append(f" | {'':>23}")
                continue
            t_ours, t_peer = (
                r["first_s"] if r["warm_s"] is None else r["warm_s"] for r in (ours, peer)
            )
            cells.append(
                f" | {_ratio(t_ours, t_peer)} {_ratio(ours['mem_mib'], peer['mem_mib'])} "
                f"{_ratio(ours['mae_s'], peer['mae_s'])}"
            )
        if any(c.strip(" |") for c in cells):
            lines.append(f"{size:>5} {case:<6} {method:<15}" + "".join(cells))
    return lines


def _indicator_note(results: list[dict]) -> list[str]:
    method, case, size = INDICATOR
    pair = {
        r["target"]: r
        for r in results
        if (r["method"], r["case"], r["size"]) == INDICATOR and "error" not in r
    }
    if set(pair) != {"sdf", "pm1"}:
        return []
    sdf, pm1 = pair["sdf"], pair["pm1"]
    return [
        "",
        f"±1 indicator vs signed-distance target ({method}, {size}² {case}): MAE "
        f"{pm1['mae_s']:.3g} s vs {sdf['mae_s']:.3g} s (×{pm1['mae_s'] / sdf['mae_s']:.3g}), "
        f"max {pm1['max_s']:.3g} s vs {sdf['max_s']:.3g} s",
    ]


def _machine() -> dict:
    versions = {}
    for dist in ("numpy", "numba", "jax", "hj-reachability", "scikit-fmm"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "versions": versions,
    }


def _parse(argv: list[str] | None) -> argparse.Namespace:
    def listed(kind: type, choices: tuple) -> Callable[[str], list]:
        def parse(text: str) -> list:
            items = [kind(s) for s in text.split(",") if s.strip()]
            if kind is str:
                items = [x for s in items for x in {"ours": OURS, "peers": PEERS}.get(s, (s,))]
                bad = [x for x in items if x not in choices]
                if bad:
                    raise argparse.ArgumentTypeError(f"unknown {bad}; choose from {choices}")
            return items

        return parse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--sizes",
        type=listed(int, ()),
        default=list(SIZES),
        help="grid sizes n (n × n cells), comma-separated; default 201,401,1001",
    )
    p.add_argument(
        "--cases",
        type=listed(str, CASES),
        default=list(CASES),
        help="still, weak, strong; default all",
    )
    p.add_argument(
        "--methods",
        type=listed(str, METHODS),
        default=list(METHODS),
        help=f"from {', '.join(METHODS)} (or 'ours', 'peers'); default all",
    )
    p.add_argument(
        "--hj-max-size",
        type=int,
        default=401,
        help="largest n run through hj_reachability (default 401)",
    )
    p.add_argument(
        "--no-indicator",
        action="store_true",
        help="skip the ±1 initial-data variant of levelset-weno5 at 401² still water",
    )
    p.add_argument("--repeat", type=int, default=3, help="warm runs at most (default 3)")
    p.add_argument(
        "--budget",
        type=float,
        default=20.0,
        help="stop warm runs once a measurement has used this many seconds (default 20)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=1800.0,
        help="seconds before a measurement is abandoned (default 1800)",
    )
    p.add_argument("--json", metavar="PATH", help="also write machine info and results here")
    p.add_argument("--worker", metavar="SPEC", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.worker:
        print(json.dumps(measure(json.loads(args.worker))))
        return 0
    for method in PEERS:
        why = _peers.missing(method)
        if why and method in args.methods:
            print(f"note: {method} skipped: {why}")
            args.methods.remove(method)
    specs = _specs(args)
    print(HEADER, flush=True)
    results = []
    for i, spec in enumerate(specs):
        if i and spec["size"] != specs[i - 1]["size"]:
            print()
        result = _run(spec, args.timeout)
        results.append(result)
        print(_row(result), flush=True)
    print(
        f"\nMiB: peak RSS growth over the first call; warm MiB: the same for a warm call. "
        f"err %V: MAE over the mean exact time. miss r/u: cells wrongly reachable/unreachable "
        f"more than {BAND} cells from the exact reachable boundary."
    )
    for line in _ratios(results) + _indicator_note(results):
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": _machine(), "results": results}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
