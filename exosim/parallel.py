"""Process pools whose workers each use one BLAS thread.

One worker per core is the fastest layout for exosim's many small linear-algebra calls; letting
each worker's BLAS also start a thread per core oversubscribes the machine (measured: a 6x
slowdown of the cycle fit with two workers on two cores).

`worker_pool`'s workers also ignore SIGINT: a Ctrl-C reaches the whole process group, and the
parent alone stops the pool (the workers would each print a KeyboardInterrupt traceback).
"""

import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread_environment() -> dict[str, str]:
    """The BLAS/OpenMP thread-count variables, each "1" unless this process has its own."""
    return {name: os.environ.get(name, "1") for name in _THREAD_VARIABLES}


def single_threaded_workers() -> multiprocessing.context.BaseContext:
    """A `spawn` context whose children start with one BLAS/OpenMP thread each."""
    os.environ.update(single_thread_environment())
    return multiprocessing.get_context("spawn")


def _ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of `workers` spawned single-threaded processes that leave SIGINT to the parent."""
    return ProcessPoolExecutor(workers, mp_context=single_threaded_workers(),
                               initializer=_ignore_interrupts)
