"""KML/KMZ import of mission regions: real-format documents, round trips, hostile uploads.

The reference for every accepted document is the GeoJSON written out by hand (or the demo's own
FeatureCollection) and :func:`app.core.geometry.parse_regions`, which the import must satisfy.
"""

import io
import struct
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest
import shapely

from app.core.errors import InvalidGeometry, InvalidInput, UnreadableKml
from app.core.geometry import parse_regions
from app.core.kml import MAX_KMZ_ENTRIES, kml_to_geojson
from app.core.scenarios import DEMO

KML22 = "http://www.opengis.net/kml/2.2"
TOLERANCE = 1e-9  # degrees

# As Google Earth Pro saves a folder of two drawn polygons: styles, a LookAt, gx extensions,
# tab indentation, one line of "lon,lat,alt " tuples. R6 was drawn clockwise; R3 has a hole.
GOOGLE_EARTH_KML = """<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2" \
xmlns:kml="http://www.opengis.net/kml/2.2" xmlns:atom="http://www.w3.org/2005/Atom">
<Document>
\t<name>Walnut Grove regions.kml</name>
\t<StyleMap id="m_ylw-pushpin">
\t\t<Pair>
\t\t\t<key>normal</key>
\t\t\t<styleUrl>#s_ylw-pushpin</styleUrl>
\t\t</Pair>
\t\t<Pair>
\t\t\t<key>highlight</key>
\t\t\t<styleUrl>#s_ylw-pushpin_hl</styleUrl>
\t\t</Pair>
\t</StyleMap>
\t<Style id="s_ylw-pushpin">
\t\t<IconStyle>
\t\t\t<scale>1.1</scale>
\t\t\t<Icon>
\t\t\t\t<href>http://maps.google.com/mapfiles/kml/pushpin/ylw-pushpin.png</href>
\t\t\t</Icon>
\t\t\t<hotSpot x="20" y="2" xunits="pixels" yunits="pixels"/>
\t\t</IconStyle>
\t\t<PolyStyle>
\t\t\t<color>7f00ff55</color>
\t\t</PolyStyle>
\t</Style>
\t<Folder>
\t\t<name>Regions</name>
\t\t<open>1</open>
\t\t<LookAt>
\t\t\t<longitude>-121.5224</longitude>
\t\t\t<latitude>38.2425</latitude>
\t\t\t<altitude>0</altitude>
\t\t\t<heading>0</heading>
\t\t\t<tilt>0</tilt>
\t\t\t<range>1893.4</range>
\t\t\t<gx:altitudeMode>relativeToSeaFloor</gx:altitudeMode>
\t\t</LookAt>
\t\t<Placemark>
\t\t\t<name>R6</name>
\t\t\t<description>mid-channel upstream</description>
\t\t\t<styleUrl>#m_ylw-pushpin</styleUrl>
\t\t\t<Polygon>
\t\t\t\t<tessellate>1</tessellate>
\t\t\t\t<outerBoundaryIs>
\t\t\t\t\t<LinearRing>
\t\t\t\t\t\t<coordinates>
\t\t\t\t\t\t\t-121.5203,38.247,0 -121.5197,38.247,0 -121.5197,38.244,0 \
-121.5203,38.244,0 -121.5203,38.247,0 \n\t\t\t\t\t\t</coordinates>
\t\t\t\t\t</LinearRing>
\t\t\t\t</outerBoundaryIs>
\t\t\t</Polygon>
\t\t</Placemark>
\t\t<Folder>
\t\t\t<name>Lanes</name>
\t\t\t<Placemark>
\t\t\t\t<name>R3</name>
\t\t\t\t<styleUrl>#m_ylw-pushpin</styleUrl>
\t\t\t\t<Polygon>
\t\t\t\t\t<gx:drawOrder>1</gx:drawOrder>
\t\t\t\t\t<tessellate>1</tessellate>
\t\t\t\t\t<outerBoundaryIs>
\t\t\t\t\t\t<LinearRing>
\t\t\t\t\t\t\t<coordinates>
\t\t\t\t\t\t\t\t-121.526,38.238,0 -121.522,38.238,0 -121.522,38.242,0 \
-121.526,38.242,0 -121.526,38.238,0 \n\t\t\t\t\t\t\t</coordinates>
\t\t\t\t\t\t</LinearRing>
\t\t\t\t\t</outerBoundaryIs>
\t\t\t\t\t<innerBoundaryIs>
\t\t\t\t\t\t<LinearRing>
\t\t\t\t\t\t\t<coordinates>
\t\t\t\t\t\t\t\t-121.525,38.239,0 -121.523,38.239,0 -121.523,38.241,0 \
-121.525,38.241,0 -121.525,38.239,0 \n\t\t\t\t\t\t\t</coordinates>
\t\t\t\t\t\t</LinearRing>
\t\t\t\t\t</innerBoundaryIs>
\t\t\t\t</Polygon>
\t\t\t</Placemark>
\t\t</Folder>
\t</Folder>
</Document>
</kml>
"""

# What the document means in RFC 7946 GeoJSON: exteriors counter-clockwise, holes clockwise.
EXPECTED = {
    "type": "FeatureCollection",
    "features": [
        {
            "type": "Feature",
            "properties": {"label": "R6", "description": "mid-channel upstream"},
            "geometry": {
                "type": "Polygon",
                "coordinates": [
                    [
                        [-121.5203, 38.247],
                        [-121.5203, 38.244],
                        [-121.5197, 38.244],
                        [-121.5197, 38.247],
                        [-121.5203, 38.247],
                    ]
                ],
            },
        },
        {
            "type": "Feature",
            "properties": {"label": "R3"},
            "geometry": {
                "type": "Polygon",
                "coordinates": [
                    [
                        [-121.526, 38.238],
                        [-121.522, 38.238],
                        [-121.522, 38.242],
                        [-121.526, 38.242],
                        [-121.526, 38.238],
                    ],
                    [
                        [-121.525, 38.239],
                        [-121.525, 38.241],
                        [-121.523, 38.241],
                        [-121.523, 38.239],
                        [-121.525, 38.239],
                    ],
                ],
            },
        },
    ],
}

SQUARE = "-121.52,38.24 -121.51,38.24 -121.51,38.25 -121.52,38.25 -121.52,38.24"
OTHER_SQUARE = "-121.50,38.24 -121.49,38.24 -121.49,38.25 -121.50,38.25 -121.50,38.24"


def assert_same_geojson(got, expected, tol=TOLERANCE):
    """Equal structure, types and properties; positions equal within ``tol`` degrees."""
    assert got["type"] == expected["type"] == "FeatureCollection"
    assert len(got["features"]) == len(expected["features"])
    for g, e in zip(got["features"], expected["features"], strict=True):
        assert g["type"] == "Feature"
        assert g["properties"] == e["properties"]
        assert g["geometry"]["type"] == e["geometry"]["type"]
        assert_same_positions(g["geometry"]["coordinates"], e["geometry"]["coordinates"], tol)


def assert_same_positions(got, expected, tol):
    if np.ndim(expected) == 1:
        np.testing.assert_allclose(got, expected, rtol=0, atol=tol)
        return
    assert len(got) == len(expected)
    for g, e in zip(got, expected, strict=True):
        assert_same_positions(g, e, tol)


def polygon_xml(rings: list[str]) -> str:
    """A KML Polygon of rings given as coordinate strings, the first the outer boundary."""

    def boundary(tag, ring):
        return f"<{tag}><LinearRing><coordinates>{ring}</coordinates></LinearRing></{tag}>"

    outer, *inner = rings
    holes = "".join(boundary("innerBoundaryIs", ring) for ring in inner)
    return f"<Polygon>{boundary('outerBoundaryIs', outer)}{holes}</Polygon>"


def placemark(name: str | None, geometry: str) -> str:
    named = "" if name is None else f"<name>{name}</name>"
    return f"<Placemark>{named}{geometry}</Placemark>"


def kml(*placemarks: str) -> bytes:
    body = "".join(placemarks)
    return f'<?xml version="1.0"?><kml xmlns="{KML22}"><Document>{body}</Document></kml>'.encode()


def kmz(entries: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return buffer.getvalue()


def to_kml(collection: dict) -> bytes:
    """A KML 2.2 document of a GeoJSON FeatureCollection of labelled (Multi)Polygons.

    Positions are written with ``repr`` so they read back bit for bit.
    """
    ET.register_namespace("", KML22)

    def sub(parent, tag, text=None):
        element = ET.SubElement(parent, f"{{{KML22}}}{tag}")
        element.text = text
        return element

    def add_polygon(parent, rings):
        polygon = sub(parent, "Polygon")
        for k, ring in enumerate(rings):
            boundary = sub(polygon, "outerBoundaryIs" if k == 0 else "innerBoundaryIs")
            text = " ".join(f"{lon!r},{lat!r}" for lon, lat, *_ in ring)
            sub(sub(boundary, "LinearRing"), "coordinates", text)

    root = ET.Element(f"{{{KML22}}}kml")
    document = sub(root, "Document")
    for feature in collection["features"]:
        mark = sub(document, "Placemark")
        sub(mark, "name", feature["properties"]["label"])
        geometry = feature["geometry"]
        if geometry["type"] == "Polygon":
            add_polygon(mark, geometry["coordinates"])
        else:
            multi = sub(mark, "MultiGeometry")
            for rings in geometry["coordinates"]:
                add_polygon(multi, rings)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


# --------------------------------------------------------------------------------------------
# Documents that are accepted


def test_google_earth_document_reads_as_the_expected_geojson():
    got = kml_to_geojson(GOOGLE_EARTH_KML.encode())
    assert_same_geojson(got, EXPECTED)
    regions = parse_regions(got)
    assert list(regions) == ["R6", "R3"]
    assert regions["R3"].interiors[0].is_ccw is False
    assert regions["R3"].exterior.is_ccw and regions["R6"].exterior.is_ccw
    # Area in square degrees: the outer square minus the hole.
    assert regions["R3"].area == pytest.approx(0.004 * 0.004 - 0.002 * 0.002, rel=1e-9)


@pytest.mark.parametrize(
    "namespace",
    [None, "http://earth.google.com/kml/2.2", "http://earth.google.com/kml/2.1"],
)
def test_unnamespaced_and_legacy_namespaces_read_the_same(namespace):
    plain = GOOGLE_EARTH_KML.replace(
        'xmlns="http://www.opengis.net/kml/2.2"',
        f'xmlns="{namespace}"' if namespace else "",
    )
    assert plain != GOOGLE_EARTH_KML
    assert_same_geojson(kml_to_geojson(plain.encode()), EXPECTED, tol=0)


def test_kmz_reads_doc_kml_and_ignores_other_entries():
    archive = kmz(
        {
            "files/icon.png": b"\x89PNG\r\n\x1a\n",
            "other.kml": kml(placemark("other", polygon_xml([SQUARE]))),
            "doc.kml": GOOGLE_EARTH_KML.encode(),
        }
    )
    assert_same_geojson(kml_to_geojson(archive), EXPECTED, tol=0)


def test_kmz_without_doc_kml_reads_its_first_kml_entry():
    archive = kmz(
        {
            "readme.txt": b"regions",
            "Regions.KML": GOOGLE_EARTH_KML.encode(),
            "z.kml": kml(placemark("other", polygon_xml([SQUARE]))),
        }
    )
    assert_same_geojson(kml_to_geojson(archive), EXPECTED, tol=0)


def test_multigeometry_becomes_a_multipolygon_nested_ones_flattened():
    multi = (
        f"<MultiGeometry><MultiGeometry>{polygon_xml([SQUARE])}</MultiGeometry>"
        f"{polygon_xml([OTHER_SQUARE])}</MultiGeometry>"
    )
    got = kml_to_geojson(kml(placemark("R1", multi)))
    geometry = got["features"][0]["geometry"]
    assert geometry["type"] == "MultiPolygon"
    # In document order: the nested polygon comes first.
    assert [p[0][0] for p in geometry["coordinates"]] == [[-121.52, 38.24], [-121.50, 38.24]]
    region = parse_regions(got)["R1"]
    expected = shapely.MultiPolygon(
        [
            shapely.box(-121.52, 38.24, -121.51, 38.25),
            shapely.box(-121.50, 38.24, -121.49, 38.25),
        ]
    )
    assert shapely.equals_exact(shapely.normalize(region), shapely.normalize(expected), 1e-12)


def test_names_are_trimmed_collapsed_and_normalised():
    decomposed = "Ri\u0301o  Sacramento\n  lane"  # i + combining acute accent, wrapped text
    got = kml_to_geojson(kml(placemark(f"  {decomposed} ", polygon_xml([SQUARE]))))
    assert got["features"][0]["properties"] == {"label": "Río Sacramento lane"}


def test_demo_regions_round_trip_through_kml():
    expected = parse_regions(DEMO.regions)
    got = parse_regions(kml_to_geojson(to_kml(DEMO.regions)))
    assert list(got) == list(expected)
    for label, region in expected.items():
        # Ring orientation may change (the import winds them as RFC 7946 asks), not the shape.
        assert shapely.equals_exact(
            shapely.normalize(got[label]), shapely.normalize(region), TOLERANCE
        ), label


# --------------------------------------------------------------------------------------------
# Placemarks that are refused, with the placemark named


@pytest.mark.parametrize(
    ("geometry", "kind"),
    [
        ("<Point><coordinates>-121.52,38.24,0</coordinates></Point>", "Point"),
        (f"<LineString><coordinates>{SQUARE}</coordinates></LineString>", "LineString"),
        (f"<LinearRing><coordinates>{SQUARE}</coordinates></LinearRing>", "LinearRing"),
    ],
)
def test_points_and_lines_are_refused_naming_the_placemark(geometry, kind):
    document = kml(placemark("R1", polygon_xml([SQUARE])), placemark("launch", geometry))
    with pytest.raises(
        InvalidGeometry, match=rf"placemark 'launch' is a {kind}; regions must be areas"
    ):
        kml_to_geojson(document)


def test_multigeometry_with_a_point_is_refused():
    multi = (
        f"<MultiGeometry>{polygon_xml([SQUARE])}"
        "<Point><coordinates>-121.52,38.24</coordinates></Point></MultiGeometry>"
    )
    with pytest.raises(InvalidGeometry, match=r"placemark 'R1'.*MultiGeometry holds a Point"):
        kml_to_geojson(kml(placemark("R1", multi)))


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("", r"placemark 'R1' has no geometry"),
        (
            "<gx:Track xmlns:gx='http://www.google.com/kml/ext/2.2'/>",
            r"placemark 'R1' has no geometry",
        ),
        (polygon_xml([SQUARE]) * 2, r"placemark 'R1' has 2 geometries"),
        ("<Polygon/>", r"placemark 'R1': a Polygon needs exactly one <outerBoundaryIs>, found 0"),
        (
            "<Polygon><outerBoundaryIs/></Polygon>",
            r"placemark 'R1', outer boundary needs exactly one <LinearRing>, found 0",
        ),
        (
            "<Polygon><outerBoundaryIs><LinearRing/></outerBoundaryIs></Polygon>",
            r"placemark 'R1', outer boundary: the LinearRing has no <coordinates>",
        ),
        ("<MultiGeometry/>", r"placemark 'R1': its MultiGeometry holds no Polygon"),
    ],
)
def test_malformed_placemarks_are_named(body, message):
    with pytest.raises(InvalidGeometry, match=message):
        kml_to_geojson(kml(placemark("R1", body)))


def test_unnamed_placemark_is_named_by_its_index():
    document = kml(
        placemark("R1", polygon_xml([SQUARE])),
        placemark(None, polygon_xml([OTHER_SQUARE])),
    )
    with pytest.raises(InvalidGeometry, match=r"placemark 1 \(counting from 0.*\) has no <name>"):
        kml_to_geojson(document)
    with pytest.raises(InvalidGeometry, match=r"placemark 0 .* has no <name>"):
        kml_to_geojson(kml(placemark("  \u00a0 ", polygon_xml([SQUARE]))))


@pytest.mark.parametrize(
    "name",
    [
        "R1\u202e",  # right-to-left override: would display reversed
        "R\u200b1",  # zero-width space: looks like "R1"
        "R1\ufeff",  # byte order mark
        "R1\ue000",  # private use
    ],
)
def test_names_with_invisible_characters_are_refused(name):
    with pytest.raises(
        InvalidGeometry, match=r"placemark 0 named .*invisible or control character U\+"
    ):
        kml_to_geojson(kml(placemark(name, polygon_xml([SQUARE]))))


def test_overlong_name_is_refused_quoted_short():
    name = "Ω" * 500
    with pytest.raises(
        InvalidGeometry, match=r"placemark 0 named 'Ω{40}…'.* 500 characters"
    ) as err:
        kml_to_geojson(kml(placemark(name, polygon_xml([SQUARE]))))
    assert len(str(err.value)) < 200


def test_duplicate_names_are_refused():
    document = kml(
        placemark("R1", polygon_xml([SQUARE])), placemark("R1", polygon_xml([OTHER_SQUARE]))
    )
    with pytest.raises(
        InvalidGeometry, match=r"region 'R1' \(feature 1\): label 'R1' is already used"
    ):
        kml_to_geojson(document)


def test_document_without_placemarks_is_refused():
    with pytest.raises(InvalidGeometry, match="has no Placemark"):
        kml_to_geojson(kml())


# --------------------------------------------------------------------------------------------
# Coordinates


@pytest.mark.parametrize(
    ("tuple_text", "quoted"),
    [
        ("nan,38.24", "'nan,38.24'"),
        ("-121.52,inf", "'-121.52,inf'"),
        ("−121.52,38.24", "'−121.52,38.24'"),  # U+2212 minus sign
        ("-121.52,38.24,0,1", "'-121.52,38.24,0,1'"),
        ("-121.52;38.24", "'-121.52;38.24'"),
        ("-121.52,", "'-121.52,'"),
        ("1_000,38", "'1_000,38'"),
        ("-121.5,38.2" + "#" * 300, "'-121.5,38.2" + "#" * 29 + "…'"),
    ],
)
def test_bad_coordinate_tuple_is_quoted_with_the_placemark(tuple_text, quoted):
    ring = f"-121.52,38.24 -121.51,38.24 {tuple_text} -121.52,38.25 -121.52,38.24"
    with pytest.raises(InvalidGeometry) as err:
        kml_to_geojson(kml(placemark("R2", polygon_xml([SQUARE, ring]))))
    message = str(err.value)
    assert message.startswith("placemark 'R2', inner boundary 1: coordinate tuple 2 ")
    assert quoted in message
    assert len(message) < 250


def test_space_after_comma_is_a_bad_tuple():
    ring = "-121.52, 38.24 -121.51,38.24 -121.51,38.25 -121.52,38.24"
    with pytest.raises(InvalidGeometry, match=r"coordinate tuple 0 '-121.52,' is not lon,lat"):
        kml_to_geojson(kml(placemark("R1", polygon_xml([ring]))))


@pytest.mark.parametrize(
    ("ring", "message"),
    [
        (
            "-121.52,38.24 1e999,38.24 -121.51,38.25 -121.52,38.24",
            r"position 1 \[inf, 38.24\] is not finite",
        ),
        (
            "-121.52,38.24 200,38.24 -121.51,38.25 -121.52,38.24",
            r"position 1 has longitude 200.0 outside",
        ),
        (
            "-121.52,38.24 -121.51,91 -121.51,38.25 -121.52,38.24",
            r"position 1 has latitude 91.0 outside",
        ),
        ("-121.52,38.24 -121.51,38.24 -121.51,38.25 -121.52,38.25", r"is not closed"),
        ("-121.52,38.24 -121.51,38.24 -121.52,38.24", r"has 3 position\(s\)"),
        (
            "-121.52,38.24 -121.50,38.26 -121.50,38.24 -121.52,38.25 -121.52,38.24",
            r"is not a valid polygon: Self-intersection",
        ),
    ],
)
def test_geometry_problems_found_by_parse_regions_name_the_placemark(ring, message):
    with pytest.raises(InvalidGeometry, match=rf"region 'bad lane' \(feature 1\).*{message}"):
        kml_to_geojson(
            kml(placemark("R1", polygon_xml([SQUARE])), placemark("bad lane", polygon_xml([ring])))
        )


def test_too_many_vertices_fails_naming_the_placemark():
    document = kml(
        placemark("R1", polygon_xml([SQUARE])), placemark("R2", polygon_xml([OTHER_SQUARE]))
    )
    assert kml_to_geojson(document, max_vertices=10)
    with pytest.raises(
        InvalidGeometry,
        match=r"placemark 'R2', outer boundary: the document holds more than 9 positions",
    ):
        kml_to_geojson(document, max_vertices=9)


def test_vertex_budget_fails_before_the_tuples_are_read():
    # 200 001 tuples of junk: the count, not the first bad tuple, stops the import.
    ring = " ".join(["junk"] * 200_001)
    with pytest.raises(InvalidGeometry, match=r"more than 100,000 positions"):
        kml_to_geojson(kml(placemark("R1", polygon_xml([ring]))))


@pytest.mark.parametrize("max_vertices", [0, 3, 2.5, True, "100"])
def test_bad_max_vertices_is_refused(max_vertices):
    with pytest.raises(InvalidInput, match="max_vertices"):
        kml_to_geojson(kml(placemark("R1", polygon_xml([SQUARE]))), max_vertices=max_vertices)


# --------------------------------------------------------------------------------------------
# Hostile and unreadable files

BILLION_LAUGHS = b"""<?xml version="1.0"?>
<!DOCTYPE kml [
 <!ENTITY lol "lol">
 <!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>&lol9;</name>
</Placemark></Document></kml>
"""


def test_billion_laughs_is_refused_unexpanded():
    with pytest.raises(UnreadableKml, match=r"declares a DTD") as err:
        kml_to_geojson(BILLION_LAUGHS)
    assert "lol" not in str(err.value)


@pytest.mark.parametrize("wrap", [bytes, lambda doc: kmz({"doc.kml": doc})], ids=["kml", "kmz"])
def test_external_entities_are_never_read(tmp_path, wrap):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-TOKEN")
    for url in (secret.as_uri(), "file:///etc/passwd"):
        document = (
            f'<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY xxe SYSTEM "{url}">]>'
            f'<kml xmlns="{KML22}"><Document><Placemark><name>&xxe;</name>'
            f"{polygon_xml([SQUARE])}</Placemark></Document></kml>"
        ).encode()
        with pytest.raises(UnreadableKml, match="declares a DTD") as err:
            kml_to_geojson(wrap(document))
        assert "TOP-SECRET" not in str(err.value)
        assert "root:" not in str(err.value)


def test_external_dtd_is_refused():
    document = b'<?xml version="1.0"?><!DOCTYPE kml SYSTEM "http://example.com/kml.dtd"><kml/>'
    with pytest.raises(UnreadableKml, match="declares a DTD"):
        kml_to_geojson(document)


@pytest.mark.parametrize(
    "data",
    [
        GOOGLE_EARTH_KML.encode()[:1500],  # truncated mid-document
        b"",
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
        bytes(range(256)),
        b'{"type": "FeatureCollection", "features": []}',
        "<kml>Río</kml>".encode("latin-1"),  # declared nothing, so UTF-8, but is not
        b'<?xml version="1.0" encoding="no-such-codec"?><kml/>',
        b"<kml><Document>&undefined;</Document></kml>",
    ],
    ids=["truncated", "empty", "png", "binary", "json", "latin-1", "bad-encoding", "entity-ref"],
)
def test_non_xml_is_refused(data):
    with pytest.raises(UnreadableKml, match="not well-formed XML"):
        kml_to_geojson(data)


@pytest.mark.parametrize(
    ("document", "found"),
    [
        (
            b'<gpx xmlns="http://www.topografix.com/GPX/1/1"/>',
            r"<gpx> in namespace 'http://www.topografix.com/GPX/1/1'",
        ),
        (b"<Document><Placemark/></Document>", r"<Document>"),
        (
            b'<kml xmlns="http://example.com/not-kml"/>',
            r"<kml> in namespace 'http://example.com/not-kml'",
        ),
    ],
)
def test_xml_that_is_not_kml_is_refused(document, found):
    with pytest.raises(UnreadableKml, match=rf"not KML: its root element is {found}, not <kml>"):
        kml_to_geojson(document)


def test_file_over_max_bytes_is_refused_before_parsing():
    document = kml(placemark("R1", polygon_xml([SQUARE])))
    assert kml_to_geojson(document, max_bytes=len(document))
    with pytest.raises(
        UnreadableKml, match=rf"the file is {len(document):,} bytes; at most {len(document) - 1:,}"
    ):
        kml_to_geojson(document, max_bytes=len(document) - 1)
    huge = b"<kml>" + b" " * (8 * 2**20) + b"</kml>"
    with pytest.raises(UnreadableKml, match=r"at most 8,388,608 are accepted"):
        kml_to_geojson(huge)


@pytest.mark.parametrize("max_bytes", [0, -1, 1.5, None, True])
def test_bad_max_bytes_is_refused(max_bytes):
    with pytest.raises(InvalidInput, match="max_bytes"):
        kml_to_geojson(b"<kml/>", max_bytes=max_bytes)


def test_str_instead_of_bytes_is_refused():
    with pytest.raises(UnreadableKml, match="bytes, got str"):
        kml_to_geojson(GOOGLE_EARTH_KML)


def zip_bomb(size: int) -> bytes:
    """A KMZ whose doc.kml is ``size`` bytes of a valid-looking document (compresses ~1000×)."""
    head = kml(placemark("R1", polygon_xml([SQUARE])))[:-6]  # up to </kml>
    return kmz({"doc.kml": head + b" " * (size - len(head) - 6) + b"</kml>"})


def test_zip_bomb_declaring_its_size_is_refused_unread():
    bomb = zip_bomb(9 * 2**20)
    assert len(bomb) < 20_000
    with pytest.raises(
        UnreadableKml,
        match=r"KMZ entry 'doc.kml' declares 9,437,184 bytes uncompressed; at most 8,388,608",
    ):
        kml_to_geojson(bomb)
    with pytest.raises(
        UnreadableKml, match=r"declares 9,437,184 bytes uncompressed; at most 1,000,000"
    ):
        kml_to_geojson(bomb, max_bytes=1_000_000)


def test_zip_bomb_lying_about_its_size_is_not_decompressed_past_the_lie():
    bomb = bytearray(zip_bomb(9 * 2**20))
    lie = 1000
    struct.pack_into("<I", bomb, 22, lie)  # local file header: uncompressed size
    central = bomb.rfind(b"PK\x01\x02")
    struct.pack_into("<I", bomb, central + 24, lie)  # central directory: uncompressed size
    with pytest.raises(UnreadableKml, match=r"KMZ archive is damaged: Bad CRC-32"):
        kml_to_geojson(bytes(bomb))


def test_kmz_with_too_many_entries_is_refused():
    entries = {f"files/{k}.png": b"" for k in range(MAX_KMZ_ENTRIES)}
    entries["doc.kml"] = GOOGLE_EARTH_KML.encode()
    with pytest.raises(
        UnreadableKml, match=rf"holds {MAX_KMZ_ENTRIES + 1} files; at most {MAX_KMZ_ENTRIES}"
    ):
        kml_to_geojson(kmz(entries))


@pytest.mark.parametrize(
    ("archive", "message"),
    [
        (kmz({"files/icon.png": b"png", "kml/": b""}), "holds no .kml document"),
        (kmz({}), "holds no .kml document"),
        (kmz({"doc.kml": GOOGLE_EARTH_KML.encode()})[:300], "KMZ archive is damaged"),
        (kmz({"doc.kml": b"not xml at all"}), "not well-formed XML"),
    ],
    ids=["no-kml", "empty", "truncated", "not-xml"],
)
def test_unusable_kmz_is_refused(archive, message):
    with pytest.raises(UnreadableKml, match=message):
        kml_to_geojson(archive)


def test_directory_offset_past_the_data_is_refused():
    archive = bytearray(kmz({"doc.kml": GOOGLE_EARTH_KML.encode()}))
    end = archive.rfind(b"PK\x05\x06")
    (offset,) = struct.unpack_from("<I", archive, end + 16)
    struct.pack_into("<I", archive, end + 16, offset + 10_000)  # start of the central directory
    with pytest.raises(UnreadableKml, match="KMZ archive is damaged"):
        kml_to_geojson(bytes(archive))


def test_corrupt_deflate_stream_is_refused():
    archive = bytearray(kmz({"doc.kml": GOOGLE_EARTH_KML.encode()}))
    start = 30 + len("doc.kml")  # the compressed data follow the local header and name
    archive[start : start + 64] = b"\xff" * 64
    with pytest.raises(UnreadableKml, match="KMZ archive is damaged"):
        kml_to_geojson(bytes(archive))
