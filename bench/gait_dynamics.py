"""Reference gait and inverse dynamics: real-time factor on one core (a single-threaded worker;
best of `_REPEATS` runs: the machine is shared), and the study protocol for 20 simulated people
on all cores."""

import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from exosim.dynamics import inverse_dynamics
from exosim.gait import SPEED_GRID_M_S, gait_family, reference_gait
from exosim.model import build
from exosim.parallel import single_threaded_workers
from exosim.protocols import constant, study
from exosim.subject import DEFAULT_SUBJECT, Subject

_STUDY_SUBJECTS = 20
_QUICK_STUDY_SUBJECTS = 2
_REPEATS = 5


def _study_subject(seed: int) -> float:
    """Wall time of one simulated person's study protocol: cycles, gait and inverse dynamics."""
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    height = float(np.clip(rng.normal(1.70, 0.07), 1.5, 1.95))
    subject = Subject(height, float(np.clip(22.5 * height**2 * rng.normal(1, 0.1), 45, 110)),
                      "male" if seed % 5 < 3 else "female", seed=seed)
    trajectory = reference_gait(subject, study(), rate_hz=100)
    inverse_dynamics(build(subject, scene="none"), trajectory)
    return time.perf_counter() - start


def _one_core(seconds: float) -> tuple[float, float]:
    """Wall time of one cycle synthesis, and the fastest of `_REPEATS` runs of `seconds` of gait
    + inverse dynamics at 1.25 m/s (the cycle synthesised once; the copies of the model that
    inverse dynamics poses side by side, `exosim.dynamics.COPIES`, built in the first run), s."""
    built = build(DEFAULT_SUBJECT, scene="none")
    start = time.perf_counter()
    family = gait_family(DEFAULT_SUBJECT, (1.25,))
    synthesis = time.perf_counter() - start
    walls = []
    for _ in range(_REPEATS):
        start = time.perf_counter()
        trajectory = reference_gait(DEFAULT_SUBJECT, constant(1.25, seconds), rate_hz=100,
                                    family=family)
        inverse_dynamics(built, trajectory)
        walls.append(time.perf_counter() - start)
    return synthesis, min(walls)


def run(quick: bool) -> dict[str, float]:
    seconds = 20.0 if quick else 120.0
    # One core: a worker process with one BLAS thread, apart from what the bench has imported.
    with ProcessPoolExecutor(1, mp_context=single_threaded_workers()) as pool:
        synthesis, fastest = pool.submit(_one_core, seconds).result()
    realtime = seconds / fastest

    workers = os.cpu_count() or 1
    subjects = _QUICK_STUDY_SUBJECTS if quick else _STUDY_SUBJECTS
    start = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=single_threaded_workers()) as pool:
        per_subject = list(pool.map(_study_subject, range(subjects)))
    wall = time.perf_counter() - start
    results = {
        "gait_id_realtime_factor": realtime,
        "gait_cycle_synthesis_s": synthesis,
        "study_protocol_per_subject_s": float(np.mean(per_subject)),
        "study_protocol_cycles_per_subject": float(len(SPEED_GRID_M_S)),
        "cpu_cores": float(workers),
    }
    if quick:  # the pool's start-up once, and the people shared out over the workers
        start_up = wall - max(per_subject)
        results["study_protocol_20_subjects_estimated_wall_s"] = (
            start_up + float(np.mean(per_subject)) * _STUDY_SUBJECTS / min(workers, subjects))
    else:
        results["study_protocol_20_subjects_wall_s"] = wall
    return results
