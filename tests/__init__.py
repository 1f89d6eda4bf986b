"""driftnav's tests; the helpers they share are in tests.support."""
