"""Raw `mj_step` rate of the default subject's model: without exo, with exo, without contacts."""

import copy
import time

import mujoco

from exosim.exo import ExoSpec
from exosim.model import build
from exosim.subject import DEFAULT_SUBJECT

_RESET_EVERY = 500  # steps; the passive humanoid falls, so restart from standing this often


def steps_per_second(model: mujoco.MjModel, steps: int,
                     start_state: mujoco.MjData | None = None) -> float:
    """`mj_step` calls per wall-clock second, one thread, restarting every `_RESET_EVERY` steps
    from `start_state` (default: standing, `mj_resetData`)."""
    data = mujoco.MjData(model) if start_state is None else copy.copy(start_state)
    start = time.perf_counter()
    for _ in range(steps // _RESET_EVERY):
        if start_state is None:
            mujoco.mj_resetData(model, data)
        else:
            mujoco.mj_copyData(data, model, start_state)
        mujoco.mj_step(model, data, nstep=_RESET_EVERY)
    return steps // _RESET_EVERY * _RESET_EVERY / (time.perf_counter() - start)


def run(quick: bool) -> dict[str, float]:
    steps = 20_000 if quick else 200_000
    plain = build(DEFAULT_SUBJECT).model
    exo = build(DEFAULT_SUBJECT, ExoSpec()).model
    no_contact = build(DEFAULT_SUBJECT).model
    no_contact.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return {
        "mj_step_steps_per_s": steps_per_second(plain, steps),
        "mj_step_exo_steps_per_s": steps_per_second(exo, steps),
        "mj_step_nocontact_steps_per_s": steps_per_second(no_contact, steps),
    }
