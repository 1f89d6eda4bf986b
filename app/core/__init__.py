"""The numeric core of driftnav: pure numerics and domain, no web, database or queue code.

Grid convention for every array in this package: indexed ``[row, col] = [y, x]``, row 0 the
southern-most row; ``u`` east and ``v`` north current in m/s; metres and seconds throughout.
"""

__all__ = ["min_time_to_reach", "optimal_heading"]


def __getattr__(name: str):
    """The solvers, imported on first use: importing a submodule runs this package's
    initializer, and the stdlib-only ``app.core.onboard`` must import where numpy does not."""
    if name in __all__:
        from app.core import reach

        return getattr(reach, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
