"""Where the batches run: this process, local worker processes (``--jobs``), or a Dask cluster.

Every run is independent of the others (nothing in a run depends on which batch it is in),
so splitting the work changes no figure: the results are identical however it is split.
Runs are cut into contiguous batches; results come back in the order of the runs.

Local processes: never more than the cores (:func:`cores`) nor the batches. The workers
ignore Ctrl-C and SIGHUP; the main process, on Ctrl-C, SIGTERM or SIGHUP (the CLI turns them
into KeyboardInterrupt), terminates them and returns at once, so that no worker is left behind.
A main process killed outright (SIGKILL, the OOM killer) takes its workers with it: each ends
when its parent does (nestedctl._signals.die_with_parent), and multiprocessing's resource tracker
when the last of them has. A script calling with jobs > 1 from its top-level code without the
``__main__`` guard is told so (:func:`_unguarded_call`), not that a worker was killed.
"""

from __future__ import annotations

import ast
import collections
import contextlib
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Generator, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context, resource_tracker
from types import FrameType
from typing import Any

from nestedctl import _signals, engine
from nestedctl.batch import CHUNK, Run, RunResult, simulate
from nestedctl.engine import cores as cores  # the one core counter (re-exported: the CLI and tests use it here)
from nestedctl.errors import NestedCtlError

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


def _init_worker(parent: int = 0, parent_is_main_thread: bool = True) -> None:
    # Ctrl-C and a hang-up (to the whole process group from a terminal) are for the main process,
    # which stops the workers; SIGTERM, from it, ends a worker at once even inside the compiled
    # loop; and a worker ends with the main process, however that ends (SIGKILL, the OOM killer)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if parent:
        _signals.die_with_parent(parent, parent_is_main_thread)
    engine.threads = 1  # one process per core; no threads inside


#: The exit status of a worker that found itself running the main script's top-level code again
#: while starting (a script without ``if __name__ == "__main__":``; see :func:`_unguarded_call`).
UNGUARDED_EXIT = 86


def _guard_advice(where: str) -> str:
    return (f"--jobs: {where} calls nestedctl with jobs > 1 from its top-level code, outside "
            "'if __name__ == \"__main__\":'; the worker processes start by running the main script again "
            "(Python's 'spawn'), and there they cannot start workers of their own: put that code under the "
            "guard, or use jobs=1")


def _unguarded_call() -> str | None:
    """Where (``script.py, line N``) this call runs from the main script's top-level code unguarded.

    A process started by 'spawn' imports the main script again; a call of nestedctl with jobs > 1 at
    its top level (not under ``if __name__ == "__main__":``) then runs again in every worker, which
    cannot start processes itself: each worker fails and the pool breaks. Found from the stack (the
    main script's '<module>' frame) and the script's source: unguarded where no ``if`` testing
    ``__name__`` starts at or before the line running; None where that cannot be seen or is guarded
    (a guard of any shape counts: a refusal must never hit a script that works).
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path:
        return None  # python -c, the REPL, a notebook: spawn does not run them again
    frame: FrameType | None = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>" and frame.f_globals is vars(main)):
        frame = frame.f_back
    if frame is None:
        return None
    try:
        with open(path, "rb") as f:
            tree = ast.parse(f.read())
    except (OSError, SyntaxError, ValueError):
        return None
    line = frame.f_lineno

    for node in ast.walk(tree):
        if isinstance(node, ast.If) and node.lineno <= line and any(
                isinstance(n, ast.Name) and n.id == "__name__" for n in ast.walk(node.test)):
            return None  # under the guard, or after an 'if __name__ != "__main__": exit' (any such test)
    return f"the script {os.path.basename(path)} (line {line})"


def _check_not_bootstrapping() -> None:
    """In a worker that is starting (importing the main script again, see :func:`_unguarded_call`): end
    it quietly with :data:`UNGUARDED_EXIT`, which the main process recognises, instead of a traceback
    from multiprocessing in every worker and the rest of the script run there."""
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        os._exit(UNGUARDED_EXIT)


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (the pool needs it) with SIGHUP blocked, which it inherits.

    The tracker ignores Ctrl-C and SIGTERM but not SIGHUP: a hang-up to the process group (a closed
    terminal) killed it, and the pool's shutdown then started another, which printed a traceback per
    semaphore. Blocked, the hang-up is the main process's to handle (it stops the workers); the
    tracker ends, as it does anyway, when every process holding its pipe has ended. A SIGHUP that
    comes meanwhile waits here until the mask is restored."""
    if not hasattr(signal, "pthread_sigmask") or not hasattr(signal, "SIGHUP"):  # pragma: no cover
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGHUP})
    try:
        resource_tracker.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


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
    _check_not_bootstrapping()
    if scheduler is not None:
        check_address(scheduler)
        yield from _dask_blocks(blocks, scheduler, record_every, progress)
        return
    yield from _local_blocks(blocks, min(jobs, cores()), record_every, progress)


class _LocalRun:
    """The state of a stream of blocks run here and in ``n`` local processes: the pool (started with
    the first block worth splitting), every worker it started, the blocks handed out and not yet
    collected, and the runs finished so far."""

    def __init__(self, n: int, record_every: int | None, progress: Callable[[int], None] | None) -> None:
        self.n, self.record_every, self.progress = n, record_every, progress
        self.done = 0
        self.pool: ProcessPoolExecutor | None = None
        self.workers: set[Any] = set()  # every worker process started (their exit codes say why a pool broke)
        self.ahead: collections.deque[tuple[list[list[Run]], list[Future[list[RunResult]]]]] = collections.deque()

    def here(self, block: Sequence[Run]) -> list[RunResult]:
        """A block too small to split, simulated in this process."""
        start, progress = self.done, self.progress
        results = simulate(block, record_every=self.record_every,
                           progress=None if progress is None else (lambda k: progress(start + k)))
        self.done += len(block)
        return results

    def submit(self, batches: list[list[Run]]) -> None:
        """Hand a block's batches to the pool (started now if it is the first)."""
        if self.pool is None:
            unguarded = _unguarded_call()
            if unguarded is not None:
                raise ExecutorError(_guard_advice(unguarded))
            _start_resource_tracker()
            self.pool = ProcessPoolExecutor(max_workers=min(self.n, len(batches)), mp_context=get_context("spawn"),
                                            initializer=_init_worker,
                                            initargs=(os.getpid(),
                                                      threading.current_thread() is threading.main_thread()))
        pool = self.pool
        self.ahead.append((batches, [pool.submit(_simulate_batch, b, self.record_every) for b in batches]))
        self.workers.update((getattr(pool, "_processes", None) or {}).values())

    def collect(self) -> list[RunResult]:
        """The results of the oldest block handed out, once all its batches are back."""
        batches, futures = self.ahead.popleft()
        index = {f: i for i, f in enumerate(futures)}
        results: list[list[RunResult] | None] = [None] * len(batches)
        pending = set(futures)
        while pending:  # a timed wait: the main thread sees Ctrl-C and SIGTERM at least every POLL s
            finished, pending = wait(pending, timeout=POLL, return_when=FIRST_COMPLETED)
            for fut in finished:
                results[index[fut]] = fut.result()
                self.done += len(batches[index[fut]])
                if self.progress is not None:
                    self.progress(self.done)
        return [r for batch in results if batch is not None for r in batch]

    def stop(self) -> None:
        if self.pool is not None:
            _stop(self.pool)

    def broken(self) -> ExecutorError:
        """What to say of a pool whose worker ended abruptly."""
        if any(p.exitcode == UNGUARDED_EXIT for p in self.workers):
            return ExecutorError(_guard_advice("the main script"))
        return ExecutorError("--jobs: a worker process ended abruptly (killed, or out of memory?); "
                             "nothing was computed")


def _local_blocks(blocks: Iterable[Sequence[Run]], n: int, record_every: int | None,
                  progress: Callable[[int], None] | None) -> Generator[list[RunResult], None, None]:
    """:func:`execute_blocks` here and in ``n`` local processes."""
    run = _LocalRun(n, record_every, progress)
    try:
        for block in blocks:
            batches = _batches(block, n) if n > 1 and len(block) > 1 else []
            if len(batches) < 2:
                while run.ahead:
                    yield run.collect()
                yield run.here(block)
                continue
            run.submit(batches)
            while len(run.ahead) > AHEAD:
                yield run.collect()
        while run.ahead:
            yield run.collect()
    except BrokenProcessPool:
        run.stop()
        raise run.broken() from None
    except BaseException:  # Ctrl-C, SIGTERM, an error, or the caller closing the stream early
        run.stop()
        raise
    if run.pool is not None:
        run.pool.shutdown()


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


def _error_text(exc: BaseException) -> str:
    """``Type: message`` of ``exc``, or of the error behind it (distributed's 'in <TCPConnector ...>: '
    prefix left out)."""
    inner = exc.__cause__ or exc
    text = re.sub(r"^in <[^>]*>: ", "", str(inner))
    if not text:
        return type(inner).__name__
    return text if re.match(r"^\w+(Error|Exception): ", text) else f"{type(inner).__name__}: {text}"


def _connect_error(address: str, exc: BaseException, waited: float) -> str:
    """The line for a failed connection: a timeout only where the client waited for it (0.9 of
    :data:`DASK_TIMEOUT` at least), with the last error it met; else the error itself."""
    if waited >= 0.9 * DASK_TIMEOUT:
        return (f"--scheduler: no Dask scheduler answers at {address!r} within {DASK_TIMEOUT:g} s "
                f"(last: {_error_text(exc)})")
    return f"--scheduler: cannot connect to a Dask scheduler at {address!r}: {_error_text(exc)}"


def _dask_blocks(blocks: Iterable[Sequence[Run]], address: str, record_every: int | None,
                 progress: Callable[[int], None] | None) -> Generator[list[RunResult], None, None]:
    try:  # dask.distributed is optional (the 'dask' extra), and takes about a second to import: only here
        from dask.distributed import Client  # noqa: PLC0415 - optional (the dask extra), about 1 s to import
        from dask.distributed import as_completed as dask_completed  # noqa: PLC0415 - as above
    except ImportError:
        raise ExecutorError("--scheduler: running on a Dask cluster needs dask.distributed: "
                            "pip install 'nestedctl[dask]'") from None
    # a client whose connection fails would try to close itself again when collected, for
    # twice the timeout, and print a traceback ("Exception ignored in Client.__del__"): keep
    # hold of it and mark it closed
    client = Client.__new__(Client)
    started = time.monotonic()
    try:
        Client.__init__(client, address, timeout=DASK_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, ValueError (a bad address), TypeError (ucx:// ...)
        _abandon(client)
        raise ExecutorError(_connect_error(address, exc, time.monotonic() - started)) from None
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
