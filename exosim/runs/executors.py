"""Where the cells of a sweep or search run: a local process pool or Ray tasks.

An executor maps a picklable function over items and yields `(item, result)` pairs as they
finish, in any order. The caller (`exosim.runs.sweep`, `exosim.runs.search`) writes every result
itself, so nothing needs a shared file system: Ray workers on other machines only return their
results.

- `LocalExecutor(workers)`: one spawned process per worker, one BLAS thread each
  (`exosim.parallel`), also for one worker: multi-threaded BLAS gives results that differ in
  the last bits, and a sweep's results must not depend on where it ran.
- `RayExecutor(workers, address)`: each item is a Ray task (`ray.remote`, one CPU each) on a local
  Ray instance of `workers` CPUs, or on the running cluster at `address` ("auto" or HOST:PORT).
  Ray (`pip install exosim[ray]`) schedules; exosim only submits and waits.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Any, Protocol

from exosim.parallel import single_thread_environment, worker_pool

EXECUTORS = ("local", "ray")
_CONNECT_TIMEOUT_S = 5.0
"""How long to wait for a Ray cluster's port to accept a connection, s."""


class Executor(Protocol):
    """Runs `fn` over `items`, yielding `(item, fn(item))` as each finishes."""

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any],
                      ) -> Iterator[tuple[Any, Any]]: ...


def _check_workers(workers: int | None) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be a positive integer")
    return workers


@dataclass(frozen=True)
class LocalExecutor:
    """A process pool of `workers` (default: one per core) on this machine."""

    workers: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "workers", _check_workers(self.workers))

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any],
                      ) -> Iterator[tuple[Any, Any]]:
        items = list(items)
        if not items:
            return
        workers = min(self.workers, len(items))
        with worker_pool(workers) as pool:
            futures = {pool.submit(fn, item): item for item in items}
            try:
                for future in as_completed(futures):
                    yield futures[future], future.result()
            finally:  # also when the consumer stops early or is interrupted
                pool.shutdown(cancel_futures=True)


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of a "HOST:PORT" Ray address; ValueError naming the address otherwise."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--address {address!r} must be 'auto' or HOST:PORT (port 1-65535), "
                         f"e.g. 10.0.0.5:6379")
    return host, int(port)


def _check_reachable(address: str) -> None:
    """Fail at once if nothing listens at HOST:PORT (Ray itself would retry for minutes)."""
    host, port = parse_address(address)
    try:
        socket.create_connection((host, port), timeout=_CONNECT_TIMEOUT_S).close()
    except OSError as error:
        raise ConnectionError(f"no Ray cluster reachable at {address} ({error}); start one with "
                              f"`ray start --head --port {port}` or check the address") from None


@dataclass(frozen=True)
class RayExecutor:
    """Ray tasks on a local instance of `workers` CPUs (default: one per core), or on the
    running cluster at `address` ("auto": the one `ray start` made on this machine or
    RAY_ADDRESS; HOST:PORT: its head node), where `workers` is ignored.

    Every node must have exosim installed (the same version) in the Python that runs Ray.
    """

    workers: int | None = None
    address: str | None = None

    def __post_init__(self) -> None:
        """Checks before any work: Ray is installed, a HOST:PORT address answers."""
        object.__setattr__(self, "workers", _check_workers(self.workers))
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("--executor ray needs Ray: pip install 'exosim[ray]'") from None
        if self.address not in (None, "auto"):
            _check_reachable(self.address)

    def _connect(self) -> None:
        import ray

        # One BLAS thread per task, as the local pool: speed, and bit-identical results. A local
        # instance inherits this process's environment; a cluster's workers get it from the
        # job's runtime environment (which costs a few seconds to set up).
        options = {"log_to_driver": False, "logging_level": "warning"}
        if self.address is None:
            os.environ.update(single_thread_environment())
            ray.init(address="local", num_cpus=self.workers, include_dashboard=False, **options)
        else:  # "auto" without a cluster: ConnectionError
            ray.init(address=self.address,
                     runtime_env={"env_vars": single_thread_environment()}, **options)

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any],
                      ) -> Iterator[tuple[Any, Any]]:
        import ray

        items = list(items)
        if not items:
            return
        self._connect()
        try:
            task = ray.remote(num_cpus=1)(fn)
            pending = {task.remote(item): item for item in items}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                yield pending.pop(done[0]), ray.get(done[0])
        finally:
            ray.shutdown()


def make_executor(name: str, workers: int | None = None, address: str | None = None,
                  ) -> Executor:
    """The executor called `name` ("local" or "ray"); `address` is for Ray only."""
    if name == "local":
        if address is not None:
            raise ValueError(f"--address {address!r} needs --executor ray")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, address)
    raise ValueError(f"executor {name!r} is not one of {EXECUTORS}")
