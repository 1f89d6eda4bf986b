"""The numeric core of driftnav: pure numerics and domain, no web, database or queue code.

Grid convention for every array in this package: indexed ``[row, col] = [y, x]``, row 0 the
southern-most row; ``u`` east and ``v`` north current in m/s; metres and seconds throughout.
"""

from app.core.reach import min_time_to_reach, optimal_heading

__all__ = ["min_time_to_reach", "optimal_heading"]
