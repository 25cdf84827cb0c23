"""Plain helpers shared by several test modules (not tests, not fixtures): processes and their
status, run folders, the namespace cluster, fake zenoh samples, a recorded log and paths into
parsed documents.

The fixtures built on them (``procs``, ``cluster``) are in tests/conftest.py; test modules
import what they call from here, never from another test module.
"""
