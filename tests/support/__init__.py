"""Helpers shared between test modules, imported as ``tests.support.<module>``.

Fixtures stay in the conftest.py files; a test module imports no other test module, whatever
two of them share lives here.
"""
