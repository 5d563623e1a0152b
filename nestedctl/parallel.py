"""Where the batches run: this process, local worker processes (``--jobs``), or a Dask cluster.

Every run is independent of the others (nothing in a run depends on which batch it is in),
so splitting the work changes no figure: the results are identical however it is split.
Runs are cut into contiguous batches; results come back in the order of the runs.

Local processes: never more than the cores (:func:`cores`) nor the batches. The workers
ignore Ctrl-C; the main process, on Ctrl-C or SIGTERM (the CLI turns SIGTERM into
KeyboardInterrupt), terminates them and returns at once, so that no worker is left behind.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import re
import signal
from collections.abc import Callable, Generator, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

from nestedctl import engine
from nestedctl.errors import NestedCtlError
from nestedctl.simulate import CHUNK, Run, RunResult, simulate

#: Seconds to wait for a Dask scheduler to answer.
DASK_TIMEOUT = 5.0
#: Seconds between looks at the workers' results (the main process sees signals at least this often).
POLL = 0.2
#: Seconds to wait for a terminated worker to go before killing it.
STOP_GRACE = 2.0
#: A Dask scheduler address: tcp://, tls:// or ws(s):// followed by host:port, host:port, or inproc://.
ADDRESS = re.compile(r"^(?:(?:tcp|tls|wss?)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}/?$"
                     r"|^inproc://\S+$")


class ExecutorError(NestedCtlError, RuntimeError):
    """The work could not be handed out (no such scheduler, bad job count, ...)."""


def _batches(runs: Sequence[Run], n: int) -> list[list[Run]]:
    size = max(1, min(CHUNK, math.ceil(len(runs) / n)))
    return [list(runs[i:i + size]) for i in range(0, len(runs), size)]


def cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _init_worker() -> None:
    # Ctrl-C (to the whole process group from a terminal) is for the main process, which
    # stops the workers; SIGTERM, from it, ends a worker at once even inside the compiled loop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    engine.threads = 1  # one process per core; no threads inside


def _stop(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's workers, shut it down without waiting, and reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(STOP_GRACE)
        if p.is_alive():
            p.kill()
            p.join(STOP_GRACE)


def _simulate_batch(batch: list[Run], record_every: int | None) -> list[RunResult]:
    return simulate(batch, record_every=record_every)


def execute(runs: Sequence[Run], jobs: int = 1, scheduler: str | None = None, record_every: int | None = None,
            progress: Callable[[int], None] | None = None) -> list[RunResult]:
    """Simulate ``runs`` here (``jobs = 1``), in ``jobs`` local processes, or on the Dask ``scheduler``."""
    with contextlib.closing(execute_blocks([runs], jobs, scheduler, record_every, progress)) as blocks:
        return [r for block in blocks for r in block]


#: Blocks handed out ahead of the one whose results are awaited (the workers never wait for the caller).
AHEAD = 1


def execute_blocks(blocks: Iterable[Sequence[Run]], jobs: int = 1, scheduler: str | None = None,
                   record_every: int | None = None, progress: Callable[[int], None] | None = None
                   ) -> Generator[list[RunResult], None, None]:
    """Simulate each block of runs as :func:`execute` would, yielding each block's results in order.

    The blocks are drawn from ``blocks`` only as the work needs them (at most :data:`AHEAD` beyond the
    one being awaited), so a caller that builds the blocks lazily and keeps only each block's table
    holds a few blocks of runs whatever their number. ``progress`` is told the runs finished so far
    over all the blocks. One pool of local processes (or one Dask client) serves the whole stream.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ExecutorError(f"--jobs: {jobs!r} must be a whole number >= 1")
    if scheduler is not None:
        check_address(scheduler)
        yield from _dask_blocks(blocks, scheduler, record_every, progress)
        return
    n = min(jobs, cores())
    done = 0
    pool: ProcessPoolExecutor | None = None
    ahead: collections.deque[tuple[list[list[Run]], list[Future[list[RunResult]]]]] = collections.deque()

    def local(block: Sequence[Run]) -> list[RunResult]:  # a block too small to split: here
        start = done
        return simulate(block, record_every=record_every,
                        progress=None if progress is None else (lambda k: progress(start + k)))

    def collect() -> list[RunResult]:
        nonlocal done
        batches, futures = ahead.popleft()
        index = {f: i for i, f in enumerate(futures)}
        results: list[list[RunResult] | None] = [None] * len(batches)
        pending = set(futures)
        while pending:  # a timed wait: the main thread sees Ctrl-C and SIGTERM at least every POLL s
            finished, pending = wait(pending, timeout=POLL, return_when=FIRST_COMPLETED)
            for fut in finished:
                results[index[fut]] = fut.result()
                done += len(batches[index[fut]])
                if progress is not None:
                    progress(done)
        return [r for batch in results if batch is not None for r in batch]

    try:
        for block in blocks:
            batches = _batches(block, n) if n > 1 and len(block) > 1 else []
            if len(batches) < 2:
                while ahead:
                    yield collect()
                results = local(block)
                done += len(block)
                yield results
                continue
            if pool is None:
                pool = ProcessPoolExecutor(max_workers=min(n, len(batches)), mp_context=get_context("spawn"),
                                           initializer=_init_worker)
            ahead.append((batches, [pool.submit(_simulate_batch, b, record_every) for b in batches]))
            while len(ahead) > AHEAD:
                yield collect()
        while ahead:
            yield collect()
    except BrokenProcessPool:
        if pool is not None:
            _stop(pool)
        raise ExecutorError("--jobs: a worker process ended abruptly (killed, or out of memory?); "
                            "nothing was computed") from None
    except BaseException:  # Ctrl-C, SIGTERM, an error, or the caller closing the stream early
        if pool is not None:
            _stop(pool)
        raise
    if pool is not None:
        pool.shutdown()


def check_address(address: str) -> None:
    """Refuse what cannot be a Dask scheduler address, before any attempt to connect."""
    m = ADDRESS.match(address.strip())
    port = address.strip().rstrip("/").rsplit(":", 1)[-1]
    if m is None or (port.isdigit() and not 0 < int(port) < 65536):
        raise ExecutorError(f"--scheduler: {address!r} is not a scheduler address; give tcp://HOST:PORT, "
                            "tls://HOST:PORT or HOST:PORT (e.g. tcp://10.0.0.5:8786)")


def _abandon(client: object) -> None:
    """Mark a client that never connected as closed (its __del__ then does nothing) and stop its loop."""
    with contextlib.suppress(Exception):
        client.status = "closed"  # type: ignore[attr-defined]
    with contextlib.suppress(Exception):
        client._loop_runner.stop()  # type: ignore[attr-defined]


def _dask_blocks(blocks: Iterable[Sequence[Run]], address: str, record_every: int | None,
                 progress: Callable[[int], None] | None) -> Generator[list[RunResult], None, None]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ExecutorError("--scheduler: running on a Dask cluster needs dask.distributed: "
                            "pip install 'nestedctl[dask]'") from None
    # a client whose connection fails would try to close itself again when collected, for
    # twice the timeout, and print a traceback ("Exception ignored in Client.__del__"): keep
    # hold of it and mark it closed
    client = Client.__new__(Client)
    try:
        Client.__init__(client, address, timeout=DASK_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, ValueError (a bad address), TypeError (ucx:// ...)
        _abandon(client)
        raise ExecutorError(f"--scheduler: no Dask scheduler answers at {address!r} "
                            f"within {DASK_TIMEOUT:g} s ({type(exc).__name__})") from None
    except BaseException:
        _abandon(client)
        raise
    try:
        n_workers = max(1, sum(client.nthreads().values()))
        done = 0
        ahead: collections.deque[tuple[list[list[Run]], list[Any]]] = collections.deque()

        def collect() -> list[RunResult]:
            nonlocal done
            batches, futures = ahead.popleft()
            index = {f.key: i for i, f in enumerate(futures)}
            results: list[list[RunResult] | None] = [None] * len(batches)
            with client.as_current():
                for fut in dask_completed(futures):
                    i = index[fut.key]
                    results[i] = fut.result()
                    done += len(batches[i])
                    if progress is not None:
                        progress(done)
            return [r for batch in results if batch is not None for r in batch]

        for block in blocks:
            batches = _batches(block, 4 * n_workers)
            ahead.append((batches, client.map(_simulate_batch, batches, record_every=record_every, pure=False)))
            while len(ahead) > AHEAD:
                yield collect()
        while ahead:
            yield collect()
    finally:
        client.close()
