"""Speed sweeps: the default sweep on all cores (local pool), and Ray's speed-up from 1 to 2
workers on a small sweep, measured side by side (Ray start-up included in both)."""

import os
import resource
import tempfile
import time

from exosim.runs.executors import Executor, LocalExecutor, RayExecutor
from exosim.runs.sweep import SweepConfig, run_sweep

_QUICK_SPEED_STRIDE = 7
"""--quick runs every 7th speed of the default sweep (4 of 28) and scales its time to all 28."""


def _timed(config: SweepConfig, executor: Executor) -> tuple[float, float]:
    """(wall s, CPU s of the worker processes reaped) of `config` in a fresh folder; the CPU
    time counts local pool workers only (Ray's belong to its own processes)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        run_sweep(config, folder, executor, progress=False)
        wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def run(quick: bool) -> dict[str, float]:
    default = SweepConfig()
    config = SweepConfig(speeds_m_s=default.speeds_m_s[::_QUICK_SPEED_STRIDE]) if quick \
        else default
    n_cells = len(config.cells)
    wall, cpu = _timed(config, LocalExecutor())
    results = {
        "sweep_cells_per_s": n_cells / wall,
        "sweep_cell_cpu_s": cpu / n_cells,
        "sweep_seconds_per_cell_s": config.seconds,
        "cpu_cores": float(os.cpu_count() or 1),
        ("sweep_default_estimated_wall_s" if quick else "sweep_default_wall_s"):
            wall * len(default.cells) / n_cells,
    }
    try:
        import ray  # noqa: F401
    except ImportError:
        return results  # pip install 'exosim[ray]' for ray_speedup_2_workers
    small = SweepConfig(speeds_m_s=default.speeds_m_s[::14 if quick else 7],
                        conditions=("assist-off", "assist-on"))
    one, _ = _timed(small, RayExecutor(workers=1))
    two, _ = _timed(small, RayExecutor(workers=2))
    results["ray_speedup_2_workers"] = one / two
    return results
