"""Controller tick latency: one `step(sample)` — estimator, decoder, mid level, safety layer and
walking gate — per controller, on a walking encoder stream, one torch thread.

`controller_tick_us` is the GMF controller in streaming mode (the O(1) tick of issue 5; target
<= 15 µs, the study's GRU took 1.34 ms per estimate), with the shipped weights
(`controllers.gmf.DEFAULT_WEIGHTS`) when they exist, else a model trained for two epochs
(`bench.estimation.train_quick`): the cost does not depend on the values of the weights. Each
figure is the best of `_REPEATS` runs over the stream (the machine is shared).
"""

import math
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench.estimation import train_quick
from controllers.gmf import DEFAULT_WEIGHTS, GMFController
from exosim.control import Controller, EncoderSample, make_controller
from exosim.subject import Subject
from training.export import export

_RATE_HZ = 100.0
_REPEATS = 5


def _walking(ticks: int) -> list[EncoderSample]:
    """Hip angles of a 1 Hz stride (20° ± 20°, the legs in antiphase) and a true moment."""
    samples = []
    for i in range(ticks):
        time_s = i / _RATE_HZ
        swing = math.sin(2 * math.pi * time_s)
        samples.append(EncoderSample(time_s, np.radians([20.0 + 20.0 * swing, 20.0 - 20.0 * swing]),
                                     np.array([0.8 * swing, -0.8 * swing])))
    return samples


def tick_us(controller: Controller, subject: Subject, samples: list[EncoderSample]) -> float:
    """Best of `_REPEATS` mean `step` times over `samples`, µs."""
    best = math.inf
    for _ in range(_REPEATS):
        controller.reset(subject, 1.0 / _RATE_HZ)
        step = controller.step
        start = time.perf_counter()
        for sample in samples:
            step(sample)
        best = min(best, time.perf_counter() - start)
    return best / len(samples) * 1e6


def _gmf_ticks(path: Path, samples: list[EncoderSample]) -> dict[str, float]:
    streaming = GMFController(path, mode="streaming")
    mass, height = (float(np.mean(r)) for r in (streaming.weights.body_range.mass_kg,
                                                streaming.weights.body_range.height_m))
    subject = Subject(height_m=height, mass_kg=mass)
    return {"controller_tick_us": tick_us(streaming, subject, samples),
            "controller_tick_gmf_exact_us": tick_us(GMFController(path, mode="exact"), subject,
                                                    samples)}


def run(quick: bool) -> dict[str, float]:
    samples = _walking(2000 if quick else 20000)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if DEFAULT_WEIGHTS.exists():
            results = _gmf_ticks(DEFAULT_WEIGHTS, samples)
        else:
            with tempfile.TemporaryDirectory() as folder:
                path = Path(folder) / "gmf.safetensors"
                export(train_quick(quick=True), path)
                results = _gmf_ticks(path, samples)
        subject = Subject(height_m=1.70, mass_kg=67.0)
        for name in ("oracle", "dof", "phase"):
            results[f"controller_tick_{name}_us"] = tick_us(make_controller(name), subject,
                                                            samples)
        return results
    finally:
        torch.set_num_threads(threads)
