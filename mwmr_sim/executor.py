"""One executor for campaigns: local processes by default, a Dask cluster when given its address.

Experiments, sweeps and tuning trials all submit *tasks*: a module-level
function and plain, picklable data (never a live object). The same task
gives the same result wherever it runs, so an experiment on a cluster
equals the local one to the last bit (a test holds it to 1e-12).

* :class:`InlineExecutor`: this process, one task at a time (``--jobs 1``,
  debugging, profiling);
* :class:`ProcessExecutor`: a ``concurrent.futures.ProcessPoolExecutor``
  (``--jobs N``, the default with one process per core);
* :class:`DaskExecutor`: a ``dask.distributed.Client`` on a running
  scheduler (``--dask tcp://host:8786``). Every worker needs this package
  installed at the same version (the executor checks at connection).

Results come back to the caller, which writes every file: workers never
touch the caller's disk, so a cluster needs no shared file system.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterator, Sequence

from mwmr_control.validation import ConfigError

#: How long to wait for a Dask scheduler before giving up [s].
CONNECT_TIMEOUT_S = 10.0


class CampaignExecutor(ABC):
    """Runs picklable tasks somewhere; use as a context manager."""

    #: Tasks that can run at once (what a tuner keeps in flight).
    workers: int = 1
    #: Where the tasks run, for messages (``local, 2 processes``, ``dask tcp://...``).
    description: str = ""

    @abstractmethod
    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Start ``fn(*args)``; returns a future (``.result()``)."""

    @abstractmethod
    def wait_first(self, futures: set) -> tuple[set, set]:
        """Block until at least one of ``futures`` is done; returns (done, not done)."""

    def close(self) -> None:
        """Release the workers (or the connection)."""

    def __enter__(self) -> "CampaignExecutor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(task))`` for every task, as they finish.

        At most ``2 * workers`` tasks are in flight, so a long campaign's
        inputs and results never pile up in memory on the scheduler.
        """
        pending: dict[Any, int] = {}
        queue = iter(enumerate(tasks))
        limit = max(1, 2 * self.workers)

        def top_up() -> None:
            while len(pending) < limit:
                try:
                    index, task = next(queue)
                except StopIteration:
                    return
                pending[self.submit(fn, task)] = index

        top_up()
        while pending:
            done, _ = self.wait_first(set(pending))
            for future in done:
                index = pending.pop(future)
                yield index, future.result()
            top_up()

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], progress: Any = None) -> list[Any]:
        """``[fn(task) for task in tasks]`` in task order; ``progress.update(1)`` per finished task."""
        results: list[Any] = [None] * len(tasks)
        for index, result in self.imap_unordered(fn, tasks):
            results[index] = result
            if progress is not None:
                progress.update(1)
        return results


class InlineExecutor(CampaignExecutor):
    """Runs each task at once in this process (futures come back already done)."""

    def __init__(self) -> None:
        self.workers = 1
        self.description = "this process"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - re-raised by .result(), as a pool would
            future.set_exception(exc)
        return future

    def wait_first(self, futures: set) -> tuple[set, set]:
        return set(futures), set()


class ProcessExecutor(CampaignExecutor):
    """A pool of local worker processes."""

    def __init__(self, jobs: int) -> None:
        self.workers = max(1, int(jobs))
        self.description = f"local, {self.workers} processes"
        self._pool = ProcessPoolExecutor(max_workers=self.workers)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self._pool.submit(fn, *args)

    def wait_first(self, futures: set) -> tuple[set, set]:
        done, pending = wait(futures, return_when=FIRST_COMPLETED)
        return set(done), set(pending)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _worker_version() -> str:
    """Runs on each Dask worker: the package version it imports (fails if it cannot)."""
    from mwmr_control import __version__
    import mwmr_sim.batch  # noqa: F401 - what every task needs

    return __version__


class DaskExecutor(CampaignExecutor):
    """Tasks on a Dask cluster, through ``dask.distributed.Client``.

    Parameters
    ----------
    address : str, optional
        Scheduler address (``tcp://host:8786``; ``host:8786`` works too).
    client : distributed.Client, optional
        An existing client (e.g. on a ``LocalCluster`` in a test); not closed by :meth:`close`.

    Raises
    ------
    ConfigError
        No scheduler at the address, no workers, or workers without this package.
    """

    def __init__(self, address: str | None = None, client: Any = None) -> None:
        try:
            import distributed
        except ImportError:
            raise ConfigError("--dask needs dask.distributed: pip install 'dask[distributed]' "
                              "(the package's 'cluster' extra)") from None
        self._distributed = distributed
        self._own = client is None
        if client is None:
            try:
                client = distributed.Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError(f"--dask {address!r}: no Dask scheduler answers there within "
                                  f"{CONNECT_TIMEOUT_S:.0f} s ({type(exc).__name__}); start one with "
                                  "`dask scheduler` and workers with `dask worker ADDRESS`") from None
        self.client = client
        try:
            versions = client.run(_worker_version)
        except Exception as exc:  # noqa: BLE001 - anything a worker raised: name it in one line
            self.close()
            raise ConfigError(f"--dask {self._address()}: the workers cannot import mwmr_sim "
                              f"({type(exc).__name__}: {exc}); install this package on every worker") from None
        if not versions:
            self.close()
            raise ConfigError(f"--dask {self._address()}: the scheduler has no workers; start some with "
                              f"`dask worker {self._address()}`")
        from mwmr_control import __version__

        stale = sorted({v for v in versions.values() if v != __version__})
        if stale:
            self.close()
            raise ConfigError(f"--dask {self._address()}: workers run mwmr {', '.join(stale)}, this machine "
                              f"{__version__}; install the same version everywhere")
        threads = sum(client.nthreads().values())
        self.workers = max(1, threads)
        self.description = f"dask {self._address()}, {len(versions)} workers, {threads} threads"

    def _address(self) -> str:
        return str(getattr(self.client.scheduler, "address", "") or "")

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        # pure=False: identical tasks (e.g. two trials with the same parameters) must both run.
        return self.client.submit(fn, *args, pure=False)

    def wait_first(self, futures: set) -> tuple[set, set]:
        done, pending = self._distributed.wait(list(futures), return_when="FIRST_COMPLETED")
        return set(done), set(pending)

    def close(self) -> None:
        if self._own and self.client is not None:
            self.client.close()
            self.client = None


def make_executor(jobs: int | None = None, dask: str | None = None) -> CampaignExecutor:
    """The executor for ``--jobs`` / ``--dask``: Dask when an address is given, else local processes.

    ``jobs`` defaults to the number of cores; 1 runs inline.
    """
    if dask:
        return DaskExecutor(dask)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise ConfigError(f"--jobs = {jobs} is invalid: allowed an integer >= 1")
    return InlineExecutor() if jobs == 1 else ProcessExecutor(jobs)


def add_executor_arguments(parser: Any) -> None:
    """``--jobs`` and ``--dask`` on an argparse parser (the same words in every campaign command)."""
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="local worker processes (1: run in this process)")
    parser.add_argument("--dask", default=None, metavar="SCHEDULER_ADDRESS",
                        help="run on a Dask cluster instead (e.g. tcp://10.0.0.5:8786; start it with `dask "
                             "scheduler` and `dask worker ADDRESS` on each machine, this package installed)")

