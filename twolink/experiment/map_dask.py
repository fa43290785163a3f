"""A map's points on a Dask cluster (``twolink run MAP --scheduler ADDRESS``), each fault one line within a bound.

`run_on_dask` hands every point to ``dask.distributed`` workers and the rows back to the map
as they arrive. Whatever goes wrong with the cluster ends the run with a `MapError` (one
line; ``twolink run`` exits 2), never a hang or a raw traceback:

* **The address** is checked before anything connects (`check_scheduler_address`): scheme,
  host, port; ``tls://`` needs certificates in the Dask configuration.
* **The connection and Dask's handshake** have ``connect_timeout`` together. distributed
  bounds only the TCP connect: a silent listener, or a dashboard's port, would be waited on
  for ever, and an HTTP server's reply would be read as the length of a frame (3 EiB). So a
  probe asks what answers (``identity``) first, and only a scheduler is used.
* **No worker** for ``no_workers_timeout`` seconds (none at the start, or the last one died
  mid-map: the scheduler keeps the points waiting) stops the map. The points finished so far
  are in the point cache, so a re-run computes only the others.
* **A scheduler that stops answering** but keeps its connection open (stopped, a network
  partition) is asked nothing without a bound: every look at its worker count (`_worker_count`)
  has ``connect_timeout`` (distributed's ``Client.scheduler_info`` has none), after which
  the map stops; a signal is seen while it waits.
* **A point whose workers died** (distributed's ``KilledWorker``), points cancelled because
  the scheduler went away, and a worker running other twolink code.

Signals are deferred while this process waits on the client's threads
(`rundir.signals_as_interrupt`), as in the local pool.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from .points import evaluate_remote, point_key
from .rundir import raise_if_interrupted, signals_as_interrupt

__all__ = ["MapError", "NO_WORKERS_TIMEOUT", "check_scheduler_address", "run_on_dask"]

#: Seconds a Dask map waits with no worker before it stops (``--no-workers-timeout``).
NO_WORKERS_TIMEOUT = 30.0
#: Seconds between looks at the scheduler's worker count while no result comes.
_WORKER_LOOK = 1.0
#: Schemes of host:port addresses, and those of them that need TLS certificates.
_HOST_PORT_SCHEMES, _TLS_SCHEMES = ("tcp", "tls", "ws", "wss"), ("tls", "wss")
_EXAMPLE = "tcp://127.0.0.1:8786"


class MapError(Exception):
    """The map cannot run (no Dask, no scheduler, a worker with other code); one line for the user."""


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise MapError("--scheduler needs dask.distributed: pip install 'twolink[dask]'") from None
    return distributed


def check_scheduler_address(address: str) -> str:
    """``address`` when it is a well-formed Dask address (``tcp://HOST:PORT``, ``HOST:PORT``, ...).

    Raises `MapError` naming the address and its problem (empty, unknown scheme, no port ...).
    Does not connect.
    """
    _distributed()
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port

    def bad(problem: str) -> MapError:
        return MapError(f"scheduler address {address!r}: {problem}")

    if not address.strip():
        raise bad(f"empty; give the address `dask scheduler` prints, e.g. {_EXAMPLE}")
    if address != address.strip() or any(c.isspace() for c in address):
        raise bad("contains spaces")
    try:
        scheme, location = parse_address(address, strict=False)
        registry.get_backend(scheme)
    except ValueError as err:
        raise bad(str(err)) from None
    if scheme in _HOST_PORT_SCHEMES:
        try:
            host, port = parse_host_port(location)
        except ValueError as err:
            problem = "no port" if "missing port" in str(err) else f"{location!r} is not host:port"
            raise bad(f"{problem}; give e.g. {_EXAMPLE} (IPv6: tcp://[::1]:8786)") from None
        if not host:
            raise bad(f"no host; give e.g. {_EXAMPLE}")
        if not 0 < port < 65536:
            raise bad(f"port {port} is not in 1-65535")
    if scheme in _TLS_SCHEMES and _connection_args().get("ssl_context") is None:
        raise bad(f"{scheme}:// needs TLS certificates in the Dask configuration (distributed.comm.tls.ca-file, "
                  ".client.cert, .client.key)")
    return address


def _connection_args() -> dict[str, Any]:
    """How the client connects, from the Dask configuration (``distributed.comm.tls.*`` certificates)."""
    from distributed.security import Security

    return Security().get_connection_args("client")


async def _identity(address: str, connection_args: dict[str, Any], timeout: float) -> Any:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout, **connection_args)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def _probe(address: str, connection_args: dict[str, Any], timeout: float) -> dict[str, Any]:
    """What answers at ``address`` (its ``identity``), or `MapError` within ``timeout`` + 2 s.

    distributed's ``connect`` gives up connecting after ``timeout`` (an OSError), then waits
    without a bound for the handshake; the 2 s more tell the two apart. In a thread of its
    own, with its own event loop: the caller may be in one (a notebook).
    """
    outcome: dict[str, Any] = {}
    bound = timeout + 2.0

    def probe() -> None:
        try:
            outcome["reply"] = asyncio.run(asyncio.wait_for(_identity(address, connection_args, timeout), bound))
        except BaseException as err:  # noqa: BLE001 - reported below
            outcome["error"] = err

    thread = threading.Thread(target=probe, name="twolink-dask-probe", daemon=True)
    thread.start()
    thread.join(bound + 5.0)
    cannot = f"cannot connect to the Dask scheduler at {address}"
    err = outcome.get("error", None if "reply" in outcome else TimeoutError())
    if isinstance(err, TimeoutError):
        raise MapError(f"{cannot}: connected, but no Dask handshake within {bound:g} s (is another server, such "
                       "as the dashboard, at that port?)")
    if isinstance(err, OSError):
        raise MapError(f"{cannot}: {err}")
    reply = outcome.get("reply")
    if err is not None or not isinstance(reply, dict):
        raise MapError(f"{cannot}: what answers there does not speak Dask's protocol (an HTTP server, such as the "
                       "dashboard?)")
    if reply.get("type") != "Scheduler":
        raise MapError(f"{cannot}: it is a Dask {reply.get('type') or 'server'}, not a scheduler; give the "
                       "address `dask scheduler` prints")
    return reply


def _client(address: str, timeout: float) -> Any:
    """A client of the scheduler at ``address``, after `_probe` has shown one answers there."""
    from distributed import Client

    _probe(address, _connection_args(), timeout)
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except Exception as err:  # noqa: BLE001 - whatever distributed raises, one line
        raise MapError(f"cannot connect to the Dask scheduler at {address}: {type(err).__name__}: {err}") from None


#: Seconds between looks at the signals while waiting for the scheduler's answer.
_SIGNAL_LOOK = 0.25


def _worker_count(client: Any, scheduler: str, timeout: float) -> int:
    """How many workers the scheduler has, asked within ``timeout`` seconds (`MapError` after
    them, or when the connection fails); the signals are looked at while it answers."""
    ask = asyncio.wait_for(client.scheduler.identity(n_workers=0), timeout)
    answer = asyncio.run_coroutine_threadsafe(ask, client.loop.asyncio_loop)
    deadline = time.monotonic() + timeout + 2.0  # the event loop's own bound, and one here
    try:
        while True:
            raise_if_interrupted()
            try:
                info = answer.result(_SIGNAL_LOOK)
                break
            except concurrent.futures.TimeoutError:
                if time.monotonic() > deadline:
                    raise TimeoutError from None
    except (TimeoutError, asyncio.TimeoutError):
        raise MapError(f"the Dask scheduler at {scheduler} did not answer within {timeout:g} s (stopped, or "
                       "the network is down); the points computed so far are in the point cache") from None
    except OSError as err:
        raise MapError(f"lost the Dask scheduler at {scheduler}: {type(err).__name__}: {err}; the points computed "
                       "so far are in the point cache") from None
    finally:
        answer.cancel()
    return int(info.get("n_workers", len(info.get("workers") or ()))) if isinstance(info, dict) else 0


def run_on_dask(todo: Sequence[tuple[int, dict[str, Any]]], scheduler: str,
                on_result: Callable[[int, dict[str, Any]], None], version: str, *,
                connect_timeout: str | float, no_workers_timeout: float = NO_WORKERS_TIMEOUT) -> None:
    """Evaluate every ``(index, spec dict)`` on the Dask scheduler at ``scheduler``; ``on_result(index, row)``
    as each finishes. ``version``: this process's `code_version`, which every worker must run."""
    distributed = _distributed()
    import dask
    from dask.utils import parse_timedelta

    check_scheduler_address(scheduler)
    if not todo:  # every point cached
        return
    timeout = float(parse_timedelta(connect_timeout, "s"))
    # every later connection (to a worker for results, again to the scheduler) is bounded too
    with dask.config.set({"distributed.comm.timeouts.connect": timeout}):
        client = _client(scheduler, timeout)
        try:
            _run(client, distributed, todo, scheduler, on_result, version, no_workers_timeout, timeout)
        finally:
            # results still being fetched when the map stops, and the client's own stream, fail
            # as it closes; tornado and distributed log each with its traceback: nothing the
            # user needs to see
            quiet = [logging.getLogger(name) for name in ("tornado.application", "distributed.batched")]
            levels = [q.level for q in quiet]
            for q in quiet:
                q.setLevel(logging.CRITICAL + 1)
            try:
                with contextlib.suppress(Exception):
                    client.close(timeout=timeout)
            finally:
                for q, level in zip(quiet, levels):
                    q.setLevel(level)


def _run(client: Any, distributed: Any, todo: Sequence[tuple[int, dict[str, Any]]], scheduler: str,
         on_result: Callable[[int, dict[str, Any]], None], version: str, no_workers_timeout: float,
         timeout: float) -> None:
    from distributed.scheduler import KilledWorker

    keys = [f"twolink-point-{point_key(spec)[:24]}-{index}" for index, spec in todo]
    with signals_as_interrupt(deferred=True) as interrupted:
        futures = client.map(evaluate_remote, [spec for _, spec in todo], key=keys, pure=False)
        where = dict(zip((f.key for f in futures), (index for index, _ in todo)))
        completed = distributed.as_completed(futures, loop=client.loop, with_results=True, raise_errors=False)
        last_worker = next_look = time.monotonic()
        while not completed.is_empty():
            raise_if_interrupted()
            batch = completed.next_batch(block=False)
            now = time.monotonic()
            if batch:
                last_worker = now
            elif now >= next_look:
                next_look = now + _WORKER_LOOK
                if _worker_count(client, scheduler, timeout) > 0:
                    last_worker = now
                elif now - last_worker > no_workers_timeout:
                    raise MapError(f"no Dask worker at {scheduler} for {no_workers_timeout:g} s; "
                                   f"{completed.count()} of {len(futures)} points not computed (the others are in "
                                   "the point cache)")
            else:
                time.sleep(0.05)
            for future, result in batch:
                index = where[future.key]
                if future.cancelled():
                    raise MapError(f"the Dask scheduler at {scheduler} cancelled the points (it closed or lost "
                                   "this client)")
                if future.status == "error":
                    err = result[1]
                    if isinstance(err, KilledWorker):
                        raise MapError(f"point {index}: the Dask workers that ran it died (KilledWorker); see their "
                                       "logs")
                    raise err
                row, worker_version = result
                if worker_version != version:
                    raise MapError(f"a Dask worker runs other twolink code ({worker_version}, here {version}); "
                                   "install the same twolink on every worker")
                on_result(index, row)
    if interrupted():  # a signal after the last look
        raise KeyboardInterrupt(interrupted())
