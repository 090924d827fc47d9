"""Cost of a Rerun recording (`exosim.recording.record`) per simulated second: time and size."""

import tempfile
import time
from pathlib import Path

from exosim.model import build
from exosim.recording import record
from exosim.sim import SimConfig, simulate

_REPEATS = 3  # the fastest of these recordings is reported


def run(quick: bool) -> dict[str, float]:
    config = SimConfig(seconds=5.0 if quick else 20.0, condition="assist-on", controller="oracle")
    result = simulate(config)
    built = build(config.subject, exo=config.exo)
    simulated_s = len(result.time_s) / config.control_rate_hz
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.rrd"
        wall = []
        for _ in range(_REPEATS):
            start = time.perf_counter()
            record(result, path, built)
            wall.append(time.perf_counter() - start)
        size = path.stat().st_size
    return {"record_ms_per_sim_s": min(wall) / simulated_s * 1e3,
            "record_kb_per_sim_s": size / simulated_s / 1e3}
