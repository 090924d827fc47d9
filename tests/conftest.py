"""Shared fixtures, and the fast default against the full run.

`EXOSIM_FULL_TESTS=1` (scripts/test.sh, so `.ci/run`) runs the tests marked `slow` and loads the
hypothesis profile `full` (2500 examples for a test without its own `max_examples`); a plain
`pytest` leaves the slow tests out and loads `fast` (100). `-m slow` runs the slow ones alone.
"""

import os

import pytest
from hypothesis import settings

os.environ.setdefault("MUJOCO_GL", "disable")
FULL = os.environ.get("EXOSIM_FULL_TESTS") == "1"
settings.register_profile("full", max_examples=2500)
settings.register_profile("fast", max_examples=100)
settings.load_profile("full" if FULL else "fast")


def pytest_collection_modifyitems(config, items):
    """Skips the `slow` tests unless the run is full or selects by marker itself (`-m`)."""
    if FULL or config.getoption("markexpr"):
        return
    skip = pytest.mark.skip(reason="slow: EXOSIM_FULL_TESTS=1 (scripts/test.sh) or -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def family():
    """The default subject's cycle at 1.25 m/s, shared by the closed-loop tests (synthesis ~2 s);
    a module may define its own."""
    from exosim.gait import gait_family
    from exosim.subject import DEFAULT_SUBJECT

    return gait_family(DEFAULT_SUBJECT, (1.25,))
