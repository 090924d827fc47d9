import os

import pytest

os.environ.setdefault("MUJOCO_GL", "disable")


@pytest.fixture(scope="session")
def family():
    """The default subject's cycle at 1.25 m/s, shared by the closed-loop tests (synthesis ~2 s);
    a module may define its own."""
    from exosim.gait import gait_family
    from exosim.subject import DEFAULT_SUBJECT

    return gait_family(DEFAULT_SUBJECT, (1.25,))
