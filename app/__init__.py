"""driftnav: Hamilton-Jacobi navigation policies for motorized river drifters."""

__version__ = "0.1.0"
