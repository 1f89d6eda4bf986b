"""Exceptions of the numeric core.

They know nothing of HTTP: the API layer maps them to status codes in one table. Every error
about bad input is also a ``ValueError`` so plain callers can catch it the usual way.
"""

__all__ = [
    "CoreError",
    "EmptyTarget",
    "FlowFileTooLarge",
    "FlowNotCovered",
    "GridTooLarge",
    "InvalidArray",
    "InvalidFlow",
    "InvalidFlowUnits",
    "InvalidGeometry",
    "InvalidGrid",
    "InvalidInput",
    "InvalidSpacing",
    "InvalidSpeed",
    "PolicyFormatError",
    "TargetInObstacle",
    "UnreadableFlowFile",
    "UnreadableKml",
]


class CoreError(Exception):
    """Base class of every error raised by ``app.core``."""


class InvalidInput(CoreError, ValueError):
    """An argument cannot be used as given; the message says which and why."""


class InvalidArray(InvalidInput):
    """An array has the wrong shape, dtype or dimensionality."""


class InvalidFlow(InvalidInput):
    """A flow field is unusable (NaN, infinite, wrong shape)."""


class FlowNotCovered(InvalidFlow):
    """Imported flow data leave water cells without a value (outside the data, or missing)."""


class InvalidFlowUnits(InvalidFlow):
    """A current's units are missing or are not a speed the importer converts (m/s, cm/s)."""


class UnreadableFlowFile(InvalidFlow):
    """A flow file is corrupt, of an unknown layout, or lacks the variables or columns needed."""


class FlowFileTooLarge(InvalidFlow):
    """A flow file, or the array it declares, exceeds the size limit given to the importer."""


class InvalidSpeed(InvalidInput):
    """A speed is not a finite positive number of metres per second."""


class InvalidSpacing(InvalidInput):
    """A grid spacing is not a finite positive number of metres."""


class InvalidGrid(InvalidInput):
    """Grid parameters are unusable: unknown or non-metric CRS, non-finite origin, too few cells."""


class GridTooLarge(InvalidGrid):
    """The requested grid has more cells than the limit it was asked to respect."""


class InvalidGeometry(InvalidInput):
    """Mission geometry is unusable (malformed GeoJSON, invalid polygon, unknown or duplicate
    region label, empty set); the message names the region and the problem."""


class UnreadableKml(InvalidGeometry):
    """A KML or KMZ upload cannot be read: not XML, not KML, a DTD or entity declaration
    (refused, never expanded), a damaged or oversized archive, or too large a document."""


class EmptyTarget(InvalidInput):
    """The target set has no cell, so no time to reach it exists."""


class TargetInObstacle(InvalidInput):
    """Target and obstacle share cells, which makes the problem ill-posed."""


class PolicyFormatError(CoreError, ValueError):
    """Bytes are not a valid policy file: wrong magic or version, truncated, corrupted
    (CRC mismatch), oversized or inconsistent; the message names the field and offset."""
