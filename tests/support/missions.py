"""Small missions shared by the policy and simulator tests (built in seconds)."""

import numpy as np
import shapely
from pyproj import Transformer
from shapely.geometry import LineString, box, mapping

from app.core.scenarios import Scenario
from app.core.simulate import FleetConfig

ORIGIN = (629518.831, 4233479.580)  # UTM 10N of (-121.52, 38.24)
_TO_LONLAT = Transformer.from_crs(32610, 4326, always_xy=True)


def _lonlat(geom):
    def project(coords):
        lon, lat = _TO_LONLAT.transform(coords[:, 0] + ORIGIN[0], coords[:, 1] + ORIGIN[1])
        return np.column_stack([lon, lat])

    return {
        "type": "Feature",
        "properties": {},
        "geometry": _listify(mapping(shapely.transform(geom, project))),
    }


def _listify(obj):
    if isinstance(obj, dict):
        return {k: _listify(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_listify(v) for v in obj]
    return obj


def channel_scenario(
    *, a_max=0.45, b_max=0.1, a_push=0.1, discharge=288.0, half_width=60.0, barrier=False
):
    """A straight 120 m channel flowing south through a 400 × 1000 m reach: uniform current
    ``discharge / depth / width`` (0.6 m/s by default); banks band 6 m; a 20 m centre strip.

    With ``barrier``, a band ``B`` closes the west half of the channel at y = 400–440 m and
    the centre strip runs down the east half (x = 10–30 m; at the default push ``D`` begins
    about 17 m from the centre line, so a strip further east would lie wholly in it): drifters
    launched in the west half must cross over in time (the path-selection situation of the
    paper)."""
    reach = box(-200.0, 0.0, 200.0, 1000.0)
    water = box(-half_width, -10.0, half_width, 1010.0).intersection(reach)
    banks = reach.difference(box(-half_width + 6.0, -10.0, half_width - 6.0, 1010.0))
    strip_x = 20.0 if barrier else 0.0
    centre = LineString([(strip_x, 980.0), (strip_x, 20.0)]).buffer(10.0, cap_style="flat")

    def labelled(geom, label):
        feature = _lonlat(geom)
        feature["properties"] = {"label": label}
        return feature

    regions = [labelled(banks, "R1"), labelled(centre, "C")]
    if barrier:
        regions.append(labelled(box(-70.0, 400.0, 0.0, 440.0), "B"))

    def point(x, y):
        return _lonlat(LineString([(x, y), (x, y + 1)]))["geometry"]["coordinates"][0]

    return Scenario(
        name="channel",
        title="straight test channel",
        water=_lonlat(water),
        reach=_lonlat(reach),
        regions={"type": "FeatureCollection", "features": regions},
        path_choices={"only": {"shore": ["R1", "B"] if barrier else ["R1"], "center": ["C"]}},
        branches={"only": _lonlat(box(-half_width, 0.0, half_width, 200.0))},
        launch=_lonlat(LineString([(-20.0, 950.0), (20.0, 950.0)])),
        flow={
            "discharge": discharge,
            "tidal_amplitude": 0.0,
            "depth": 4.0,
            "banks": [
                {"position": point(-150.0, 500.0), "fraction": 0.0},
                {"position": point(150.0, 500.0), "fraction": 1.0},
            ],
        },
        tidal_windows=[{"name": "all-day", "start_s": 0.0, "end_s": 0.0, "phase": 0.0}],
        resolution=4.0,
        a_max=a_max,
        b_max=b_max,
        a_push=a_push,
        assignments={"only": 6},
    )


def local_xy(mission):
    """Cell centres in metres relative to the channel's local origin."""
    X, Y = mission.grid.meshgrid()
    return X - ORIGIN[0], Y - ORIGIN[1]


def channel_fleet(mission, **options):
    """A fleet of ``drifters`` (6) on the channel's one path choice from its launch line,
    the wind ``b_max`` the mission's unless given; any other option is a FleetConfig field."""
    return FleetConfig(
        assignments={"only": options.pop("drifters", 6)},
        launch=mission.launch,
        a_max=mission.a_max,
        b_max=options.pop("b_max", mission.b_max),
        **options,
    )
