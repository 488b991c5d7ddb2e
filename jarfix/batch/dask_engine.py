"""``--dask SCHEDULER``: the run's tasks on a Dask distributed cluster instead of local processes.

The tasks are those of a local run (jarfix.batch.runner): batches of files, each read, refined and
written by a worker, or, for fewer batches than workers (one very large file), chunks of its
tracks. The same functions run them, so the output is the one of ``--jobs 1``, and a bad file
gives the same one-line error while the others are done. Workers read and write the files
themselves: every worker must see the input and output paths (one machine, or a shared
filesystem). The refiner's weights are loaded once per worker process (jarfix.refine.npmodel keeps them),
not once per task. dask is imported only here, on ``--dask``.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

from jarfix.batch import housekeeping, runner
from jarfix.errors import InputError

LOCAL = "local"


class DaskPool:
    """What jarfix.batch.runner needs of a pool (``imap`` in order, ``workers``), on a distributed Client."""

    def __init__(self, client):
        self.client = client
        self.workers = max(1, sum(client.nthreads().values()))

    def imap(self, fn: Callable, items: Iterable) -> Iterator:
        futures = self.client.map(fn, list(items), pure=False)
        try:
            for i, future in enumerate(futures):
                result = future.result()
                futures[i] = None  # its result is no longer held on the cluster
                future.release()
                yield result
        finally:
            self.client.cancel([f for f in futures if f is not None])


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("--dask needs dask's distributed scheduler: pip install 'jarfix[dask]'") from None
    return distributed


@contextmanager
def connected(scheduler: str, workers: int | None) -> Iterator[DaskPool]:
    """A pool on the scheduler at ``scheduler`` (tcp://host:port), or on a local cluster of ``workers``
    single-threaded worker processes (``local``; default: one per core, as --jobs) whose scratch space
    is inside this run's own temporary folder (removed at the end, or by the next run if this one is killed)."""
    distributed = _distributed()
    if scheduler == LOCAL:
        import dask

        scratch = housekeeping.temp_folder()
        try:
            with dask.config.set({"temporary-directory": str(scratch)}):  # the scheduler's scratch space too
                cluster = distributed.LocalCluster(
                    n_workers=workers or runner.default_workers(),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    local_directory=str(scratch),
                )
            try:
                with distributed.Client(cluster) as client:
                    yield DaskPool(client)
            finally:
                cluster.close()
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        return
    check_scheduler(scheduler)
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"cannot reach the Dask scheduler ({e})", scheduler) from None
    with client:
        if not client.nthreads():
            raise InputError("the Dask scheduler has no workers (start some: dask worker SCHEDULER)", scheduler)
        yield DaskPool(client)


CONNECT_TIMEOUT_S = 30
PROBE_TIMEOUT_S = 5  # seconds to connect, and as many to answer: a scheduler answers its identity in milliseconds


def check_scheduler(scheduler: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Refuse ``scheduler`` unless a Dask scheduler answers there within ``timeout`` seconds: the
    client's own handshake waits for an answer without a limit (an HTTP server never gives one), and
    reads a banner (``SSH-2.0...``) as the length of a message to allocate."""
    import asyncio

    from distributed.comm import connect

    try:
        asyncio.get_running_loop()
        return  # called inside a running event loop (a notebook's): the client's own connection decides
    except RuntimeError:
        pass

    reach = min(timeout, CONNECT_TIMEOUT_S)  # connect() tries again until then: a refused port is said so

    async def identity():
        comm = await connect(scheduler, timeout=reach)  # its handshake then waits without a limit
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    try:
        info = asyncio.run(asyncio.wait_for(identity(), reach + timeout))
    except (asyncio.TimeoutError, TimeoutError):
        raise InputError(f"no Dask scheduler answered within {reach + timeout:g} s (is it one?)", scheduler) from None
    except OSError as e:
        raise InputError(f"cannot reach the Dask scheduler ({_one_line(e)})", scheduler) from None
    except ValueError as e:  # not an address
        raise InputError(f"not a Dask scheduler's address ({_one_line(e)})", scheduler) from None
    except Exception as e:  # noqa: BLE001 - whatever the other end sent, it is not Dask's protocol
        raise InputError(f"does not speak Dask's protocol ({type(e).__name__})", scheduler) from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise InputError("does not speak Dask's protocol (no scheduler's identity)", scheduler)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def run(
    jobs, options: runner.RunOptions, scheduler: str, workers: int | None = None, progress: bool = True
) -> Iterator[runner.FileOutcome]:
    """jarfix.batch.runner.run on a Dask cluster: the same outcomes."""
    with connected(scheduler, workers) as pool:
        yield from runner.run(jobs, options, progress=progress, pool=pool)
