"""KML and KMZ import of mission regions: Placemark polygons in, a GeoJSON FeatureCollection out.

Operators often draw regions in Google Earth rather than in the planner. This module turns such a
file into the GeoJSON that :func:`app.core.geometry.parse_regions` takes, so an upload is
validated by the same rules whichever format it arrives in. Each ``Placemark`` holding a
``Polygon`` (or a ``MultiGeometry`` of polygons) becomes one Feature labelled by its ``<name>``;
``Document`` and ``Folder`` nesting, styles and ``gx:`` extensions are ignored.

Uploads are untrusted, so parsing is defensive: the XML goes through ``defusedxml`` with DTDs
refused outright (no entity is ever expanded and no external file or URL is read), a KMZ
archive is read entry by entry within a byte limit whatever sizes it declares, and positions are
counted while the coordinates are read so an oversized document fails before it costs much.
"""

from __future__ import annotations

import io
import re
import unicodedata
import zipfile
import zlib
from typing import Any
from xml.etree.ElementTree import Element, ParseError

import defusedxml.ElementTree as DefusedET
import numpy as np
from defusedxml import DefusedXmlException

from app.core.errors import InvalidGeometry, InvalidInput, UnreadableKml
from app.core.geometry.geojson import DEFAULT_MAX_VERTICES, MAX_LABEL_LENGTH, Budget, parse_regions

__all__ = [
    "DEFAULT_MAX_BYTES",
    "KML_NAMESPACES",
    "MAX_KMZ_ENTRIES",
    "kml_to_geojson",
]

DEFAULT_MAX_BYTES = 8 * 2**20
"""Largest KML document accepted, bytes: of the upload, and of the KML decompressed from a KMZ."""

MAX_KMZ_ENTRIES = 100
"""Most files a KMZ archive may hold (a document plus its icons and overlays)."""

KML_NAMESPACES = frozenset(
    {
        "http://www.opengis.net/kml/2.2",
        "http://earth.google.com/kml/2.2",
        "http://earth.google.com/kml/2.1",
        "http://earth.google.com/kml/2.0",
        "",
    }
)
"""Namespaces of the root ``<kml>`` element accepted: OGC KML 2.2, Google's older ones, none."""

_ZIP_SIGNATURES = (b"PK\x03\x04", b"PK\x05\x06")  # a local file header; an empty archive
# What zipfile raises on a corrupt archive; ValueError: directory offsets pointing before the
# start of the data (a negative seek).
_DAMAGED_ZIP = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError)
_GEOMETRY_TAGS = frozenset(
    {"Point", "LineString", "LinearRing", "Polygon", "MultiGeometry", "Model"}
)
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_TUPLE = re.compile(rf"({_NUMBER}),({_NUMBER})(?:,{_NUMBER})?")
_QUOTE_LENGTH = 40  # characters of a bad coordinate tuple or name quoted in a message


def kml_to_geojson(
    data: bytes,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_vertices: int = DEFAULT_MAX_VERTICES,
) -> dict[str, Any]:
    """The regions of a KML or KMZ file as a GeoJSON FeatureCollection (RFC 7946, lon/lat).

    Parameters
    ----------
    data : bytes
        The uploaded file: a KML document, or a KMZ archive (recognised by the zip signature)
        whose ``doc.kml``, or else first ``.kml`` entry, is the document.
    max_bytes : int
        Largest accepted document, bytes, both as uploaded and as decompressed from a KMZ.
    max_vertices : int
        Most positions accepted in the whole document, as for
        :func:`~app.core.geometry.parse_regions`.

    Returns
    -------
    dict
        A FeatureCollection with one Feature per Placemark, in document order. Its geometry is
        a Polygon (or a MultiPolygon for a ``MultiGeometry``) of ``[lon, lat]`` degrees, the
        altitude dropped, exterior rings counter-clockwise and holes clockwise; its properties
        are ``label`` (the Placemark's ``<name>``, NFC-normalised, whitespace collapsed) and,
        when the Placemark has one, ``description``. It passes
        :func:`~app.core.geometry.parse_regions` as is (checked before returning).

    Raises
    ------
    UnreadableKml
        Not XML, not KML, a DTD or entity declaration (refused, never expanded), a damaged
        archive or one with more than :data:`MAX_KMZ_ENTRIES` entries or no ``.kml`` entry, a
        document larger than ``max_bytes``.
    InvalidGeometry
        Naming the placemark (by name, or by its index counted from 0 in document order, which
        is also its feature index) and the problem: no name, a point or line instead of an
        area, a malformed Polygon, a bad coordinate tuple (quoted), too many positions, or any
        problem :func:`~app.core.geometry.parse_regions` finds (ring not closed, out-of-range
        coordinate, self-intersection, duplicate name).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise UnreadableKml(f"a KML upload is the file's bytes, got {type(data).__name__}")
    limit = _positive_int(max_bytes, "max_bytes")
    budget = Budget(max_vertices)
    data = bytes(data)
    if len(data) > limit:
        raise UnreadableKml(
            f"the file is {len(data):,} bytes; at most {limit:,} are accepted (max_bytes)"
        )
    if data.startswith(_ZIP_SIGNATURES):
        data = _kmz_document(data, limit)
    root, prefix = _parse_xml(data)
    # Placemarks at any depth of Document/Folder nesting, in document order.
    features = [
        _feature(placemark, k, prefix, budget)
        for k, placemark in enumerate(root.iter(f"{prefix}Placemark"))
    ]
    if not features:
        raise InvalidGeometry(
            "the KML document has no Placemark; draw each region as a named polygon"
        )
    collection = {"type": "FeatureCollection", "features": features}
    # Validated in file order, so a position named in a message is the file's tuple index.
    parse_regions(collection, max_vertices=max_vertices)
    for feature in features:
        geometry = feature["geometry"]
        polygons = geometry["coordinates"]
        for rings in [polygons] if geometry["type"] == "Polygon" else polygons:
            _wind(rings)
    return collection


# --------------------------------------------------------------------------------------------
# Container and XML


def _kmz_document(data: bytes, limit: int) -> bytes:
    """The KML document inside a KMZ archive, read without trusting the sizes it declares."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            entries = archive.infolist()
            if len(entries) > MAX_KMZ_ENTRIES:
                raise UnreadableKml(
                    f"the KMZ archive holds {len(entries):,} files; at most {MAX_KMZ_ENTRIES} "
                    "are accepted"
                )
            kml = [e for e in entries if not e.is_dir() and e.filename.lower().endswith(".kml")]
            if not kml:
                raise UnreadableKml("the KMZ archive holds no .kml document (expected doc.kml)")
            entry = next((e for e in kml if e.filename == "doc.kml"), kml[0])
            where = f"KMZ entry {_quote(entry.filename)}"
            if entry.file_size > limit:
                raise UnreadableKml(
                    f"{where} declares {entry.file_size:,} bytes uncompressed; at most "
                    f"{limit:,} are accepted (max_bytes)"
                )
            with archive.open(entry) as stream:
                document = stream.read(limit + 1)
    except UnreadableKml:
        raise
    except _DAMAGED_ZIP as err:
        raise UnreadableKml(f"the KMZ archive is damaged: {err}") from None
    except (NotImplementedError, RuntimeError) as err:
        # Unsupported compression method, or an encrypted entry.
        raise UnreadableKml(f"the KMZ archive cannot be read: {err}") from None
    if len(document) > limit:
        raise UnreadableKml(
            f"{where} decompresses to more than {limit:,} bytes (max_bytes); its declared size "
            f"was {entry.file_size:,}"
        )
    return document


def _parse_xml(data: bytes) -> tuple[Element, str]:
    """The root ``<kml>`` element and the ``{namespace}`` prefix of its tags ("" for none)."""
    try:
        root = DefusedET.fromstring(data, forbid_dtd=True)
    except DefusedXmlException:
        raise UnreadableKml(
            "the document declares a DTD (<!DOCTYPE …>); KML needs none, and DTD entities can "
            "expand without bound or read local files, so the file is refused unexpanded"
        ) from None
    except (ParseError, LookupError) as err:
        raise UnreadableKml(
            f"the file is not well-formed XML ({err}); a KML file is XML, a KMZ a zip archive"
        ) from None
    ns, _, name = root.tag[1:].partition("}") if root.tag.startswith("{") else ("", "", root.tag)
    if name != "kml" or ns not in KML_NAMESPACES:
        found = f"<{name}>" + (f" in namespace {ns!r}" if ns else "")
        raise UnreadableKml(f"the XML document is not KML: its root element is {found}, not <kml>")
    return root, f"{{{ns}}}" if ns else ""


# --------------------------------------------------------------------------------------------
# Placemarks


def _feature(placemark: Element, k: int, prefix: str, budget: Budget) -> dict[str, Any]:
    label = _name(placemark, k, prefix)
    where = f"placemark {label!r}"
    geometries = [c for c in placemark if _kml_name(c, prefix) in _GEOMETRY_TAGS]
    if not geometries:
        raise InvalidGeometry(f"{where} has no geometry; draw the region as a polygon")
    if len(geometries) > 1:
        raise InvalidGeometry(
            f"{where} has {len(geometries)} geometries; a Placemark holds one (group several "
            "polygons in a MultiGeometry)"
        )
    (geometry,) = geometries
    kind = _kml_name(geometry, prefix)
    if kind == "Polygon":
        geojson = {"type": "Polygon", "coordinates": _polygon(geometry, where, prefix, budget)}
    elif kind == "MultiGeometry":
        polygons = _multi_polygon(geometry, where, prefix)
        geojson = {
            "type": "MultiPolygon",
            "coordinates": [
                _polygon(p, f"{where}, polygon {n}", prefix, budget) for n, p in enumerate(polygons)
            ],
        }
    else:
        raise InvalidGeometry(
            f"{where} is a {kind}; regions must be areas, so draw it as a Polygon"
        )
    properties = {"label": label}
    description = placemark.find(f"{prefix}description")
    if description is not None and description.text and description.text.strip():
        properties["description"] = description.text.strip()
    return {"type": "Feature", "properties": properties, "geometry": geojson}


def _kml_name(element: Element, prefix: str) -> str | None:
    """The local name of ``element`` if it is in the document's KML namespace, else None."""
    name = element.tag[len(prefix) :]
    return name if element.tag.startswith(prefix) and "}" not in name else None


def _name(placemark: Element, k: int, prefix: str) -> str:
    """The placemark's label: its ``<name>``, NFC-normalised with whitespace runs collapsed."""
    element = placemark.find(f"{prefix}name")
    text = element.text if element is not None and element.text else ""
    label = " ".join(unicodedata.normalize("NFC", text).split())
    if not label:
        raise InvalidGeometry(
            f"placemark {k} (counting from 0 in document order) has no <name>; name each "
            'region, e.g. "R1"'
        )
    junk = next((c for c in label if unicodedata.category(c).startswith("C")), None)
    if junk is not None:
        raise InvalidGeometry(
            f"placemark {k} named {_quote(label)}: the name contains the invisible or control "
            f"character U+{ord(junk):04X}; names must be plain visible text"
        )
    if len(label) > MAX_LABEL_LENGTH:
        raise InvalidGeometry(
            f"placemark {k} named {_quote(label)}: the name is {len(label)} characters long; "
            f"at most {MAX_LABEL_LENGTH} are allowed"
        )
    return label


def _multi_polygon(multi: Element, where: str, prefix: str) -> list[Element]:
    """The polygons of a MultiGeometry, nested ones flattened; any other geometry is refused."""
    polygons: list[Element] = []
    levels = [iter(multi)]  # depth first, in document order, without recursion
    while levels:
        child = next(levels[-1], None)
        if child is None:
            levels.pop()
            continue
        kind = _kml_name(child, prefix)
        if kind == "Polygon":
            polygons.append(child)
        elif kind == "MultiGeometry":
            levels.append(iter(child))
        elif kind in _GEOMETRY_TAGS:
            raise InvalidGeometry(
                f"{where}: its MultiGeometry holds a {kind}; regions must be areas, so a "
                "MultiGeometry may hold only Polygons"
            )
    if not polygons:
        raise InvalidGeometry(f"{where}: its MultiGeometry holds no Polygon")
    return polygons


def _polygon(polygon: Element, where: str, prefix: str, budget: Budget) -> list[list[list[float]]]:
    """GeoJSON rings of a KML Polygon: the outer boundary first, then the holes."""
    outer = polygon.findall(f"{prefix}outerBoundaryIs")
    if len(outer) != 1:
        raise InvalidGeometry(
            f"{where}: a Polygon needs exactly one <outerBoundaryIs>, found {len(outer)}"
        )
    inner = polygon.findall(f"{prefix}innerBoundaryIs")
    shell = _ring(outer[0], f"{where}, outer boundary", prefix, budget)
    holes = [
        _ring(b, f"{where}, inner boundary {h}", prefix, budget)
        for h, b in enumerate(inner, start=1)
    ]
    return [shell, *holes]


def _ring(boundary: Element, where: str, prefix: str, budget: Budget) -> list[list[float]]:
    """``[lon, lat]`` positions of a boundary's LinearRing, in file order."""
    rings = boundary.findall(f"{prefix}LinearRing")
    if len(rings) != 1:
        raise InvalidGeometry(f"{where} needs exactly one <LinearRing>, found {len(rings)}")
    coordinates = rings[0].find(f"{prefix}coordinates")
    if coordinates is None:
        raise InvalidGeometry(f"{where}: the LinearRing has no <coordinates>")
    tuples = (coordinates.text or "").split()
    budget.take(len(tuples), where)
    positions = []
    for n, text in enumerate(tuples):
        match = _TUPLE.fullmatch(text)
        if match is None:
            raise InvalidGeometry(
                f"{where}: coordinate tuple {n} {_quote(text)} is not lon,lat[,alt] in decimal "
                "degrees (tuples are separated by whitespace, with no space after the commas)"
            )
        positions.append([float(match[1]), float(match[2])])
    return positions


def _wind(rings: list[list[list[float]]]) -> None:
    """Reverse, in place, the rings of one polygon that do not wind as RFC 7946 §3.1.6 asks:
    the exterior counter-clockwise, the holes clockwise."""
    for k, ring in enumerate(rings):
        if (_twice_signed_area(ring) > 0) == (k > 0):
            ring.reverse()


def _twice_signed_area(positions: list[list[float]]) -> float:
    """Shoelace sum of a ring: positive when it winds counter-clockwise."""
    xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    x, y = (xy - xy[:1]).T  # about the first position, for round-off
    return float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _quote(text: str) -> str:
    """``text`` quoted for a message, cut to a readable length."""
    if len(text) > _QUOTE_LENGTH:
        text = text[:_QUOTE_LENGTH] + "…"
    return repr(text)


def _positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInput(f"{name} must be a positive integer, got {value!r}")
    return value
