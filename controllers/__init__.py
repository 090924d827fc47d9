"""Exoskeleton controllers (zero, oracle, delayed-output feedback, gait phase, GMF) and their parts.

`exosim` finds them by name through the `exosim.controllers` entry points in `pyproject.toml`;
this package imports `exosim` only.
"""
