"""Where the stages that grow with the number of scenes run: this machine's processes (`local`)
or a Ray cluster (`ray`, `pip install 'vgpi[ray]'`; `RAY_ADDRESS` or `--ray-address` picks the
cluster, none starts a local one).

Results never depend on the engine or on the number of workers: every job carries its own seed
(derived from the scene, never from the worker), and results come back in the jobs' order.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from vgpi.errors import VgpiError

ENGINES = ("local", "ray")


@dataclass(frozen=True)
class Engine:
    name: str = "local"
    workers: int | None = None  # local: processes; ray: tasks in flight (None: the cluster's CPUs)
    address: str | None = None  # ray: a cluster address (default: RAY_ADDRESS, else a local Ray)
    retries: int = 3  # ray: a task whose worker dies is run again this many times


def check_engine(engine: Engine) -> Engine:
    if engine.name not in ENGINES:
        raise VgpiError(f"--engine {engine.name}: use one of {', '.join(ENGINES)}")
    if engine.name == "ray":
        _ray()
    return engine


def _ray():
    try:
        import ray
    except ImportError:
        raise VgpiError("--engine ray needs Ray: pip install 'vgpi[ray]'") from None
    return ray


def ray_session(engine: Engine):
    """A connected `ray` module: the given cluster, RAY_ADDRESS's, or a local Ray on this machine."""
    ray = _ray()
    if ray.is_initialized():
        return ray
    address = engine.address or os.environ.get("RAY_ADDRESS")
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    if address is None and engine.workers:
        kwargs["num_cpus"] = engine.workers
    if address is not None:
        _reachable(address)
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, TimeoutError, RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise VgpiError(f"cannot reach the Ray cluster at {address}: {first}") from None
    return ray


def _reachable(address: str, timeout: float = 3.0) -> None:
    """A quick TCP check first: `ray.init` retries an unreachable address for minutes."""
    import socket

    hostport = address.split("://", 1)[-1]
    if hostport == "auto" or ":" not in hostport:
        return
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as exc:
        raise VgpiError(
            f"cannot reach the Ray cluster at {address}: {exc} (start it with `ray start --head`, "
            "or leave out --ray-address / RAY_ADDRESS for a local Ray)"
        ) from None


def map_ordered(
    fn: Callable[[Any], Any], jobs: Sequence[Any], engine: Engine = Engine(), **options: Any
) -> list[Any]:
    """[fn(job) for job in jobs], computed on the engine; the order of `jobs` is kept
    (`options`: those of `imap_ordered`)."""
    return list(imap_ordered(fn, jobs, engine, **options))


def imap_ordered(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    engine: Engine = Engine(),
    desc: str = "",
    unit: str = "job",
    progress: bool = True,
    initializer: Callable[[], None] | None = None,
) -> Iterator[Any]:
    """fn(job) for each job, yielded in the jobs' order as soon as it and those before it are
    done: the caller writes results as they come, and only a few wait in memory."""
    from tqdm.auto import tqdm

    check_engine(engine)
    bar = tqdm(total=len(jobs), desc=desc, unit=unit, disable=not progress)
    try:
        if engine.name == "ray":
            yield from _ray_imap(fn, jobs, engine, bar)
            return
        workers = engine.workers if engine.workers is not None else min(2, os.cpu_count() or 1)
        if workers > 1 and len(jobs) > 4:
            import multiprocessing as mp

            with mp.get_context("fork").Pool(workers, initializer=initializer) as pool:
                for r in pool.imap(fn, jobs, chunksize=4):
                    bar.update(1)
                    yield r
            return
        for j in jobs:
            r = fn(j)
            bar.update(1)
            yield r
    finally:
        bar.close()


def thread_imap(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 2) -> Iterator[Any]:
    """fn(item) for each item, in order, on `workers` threads with at most 2 x workers pending:
    for work that mostly releases the GIL (Arrow kernels, compression) beside Python work."""
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers) as pool:
        pending: deque = deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _ray_imap(fn, jobs: Sequence[Any], engine: Engine, bar) -> Iterator[Any]:
    ray = ray_session(engine)
    task = ray.remote(max_retries=engine.retries)(fn)
    limit = engine.workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
    refs: dict[Any, int] = {}
    done_early: dict[int, Any] = {}
    pending = iter(enumerate(jobs))
    next_k = 0

    def submit(n: int) -> None:
        for k, job in _take(pending, n):
            refs[task.remote(job)] = k

    window = 2 * limit  # bounded: at most twice the workers' jobs in flight or waiting their turn
    submit(window)
    while refs:
        done, _ = ray.wait(list(refs), num_returns=1)
        for ref in done:
            done_early[refs.pop(ref)] = ray.get(ref)
            bar.update(1)
        while next_k in done_early:
            yield done_early.pop(next_k)
            next_k += 1
        submit(window - len(refs) - len(done_early))


def _take(it: Iterable, n: int):
    for _ in range(n):
        try:
            yield next(it)
        except StopIteration:
            return
