"""Run a graph of independent units (a unit may wait for one other) on the local cores or on a
Ray cluster. Both backends run the very same functions with the same arguments, single-threaded,
so they give the same results."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from demoformer.config import BACKENDS
from demoformer.errors import UserError
from demoformer.io.process import die_with_parent, worker_context


@dataclass
class Unit:
    """One piece of work: ``fn(*args)``, started once the unit named ``after`` has finished."""

    key: str
    fn: Callable[..., Any]
    args: tuple
    after: str | None = None
    work: float = 1.0
    """Its expected work (seconds of one core): its weight in the progress bar."""
    kind: str = ""
    """Units of one kind share one correction of their expected work (``WorkMeter``)."""
    done: Callable[[], Any] | None = None
    """For a unit whose work is already done: reads its result in this process, so that no
    worker starts for it (a finished reproduction's re-run starts none)."""


class _Local:
    """A process pool over the machine's cores, its workers started with the modules of the
    units' functions imported (``worker_context``)."""

    def __init__(self, workers: int, modules: list[str]):
        self.pool = ProcessPoolExecutor(workers, mp_context=worker_context(modules),
                                        initializer=die_with_parent)  # fmt: skip

    def submit(self, unit: Unit):
        return self.pool.submit(_call, unit.fn, unit.args)

    def wait_any(self, handles: list) -> list:
        return list(wait(handles, return_when=FIRST_COMPLETED)[0])

    def result(self, handle) -> Any:
        return handle.result()

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


class _InProcess:
    """One local worker: each unit runs in this process as it is submitted, the same function
    with the same arguments as in a worker (single-threaded), without starting a worker process
    (its imports of torch and Meta-World take seconds, more than a small unit)."""

    def submit(self, unit: Unit) -> Future:
        done: Future = Future()
        done.set_result(_call(unit.fn, unit.args))
        return done

    def wait_any(self, handles: list) -> list:
        return list(handles)

    def result(self, handle: Future) -> Any:
        return handle.result()

    def close(self) -> None:
        pass


class _Ray:
    """Ray tasks of one CPU each, on a local instance or on the cluster at ``address``; a task
    whose worker process dies is run again, up to ``retries`` times (Ray's task retries)."""

    def __init__(self, workers: int, address: str | None, retries: int):
        try:
            import ray
        except ImportError:
            raise UserError("--backend ray needs Ray: pip install 'demoformer[ray]'") from None
        self.ray = ray
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        self.remote = ray.remote(num_cpus=1, max_retries=retries)(_call)

    def submit(self, unit: Unit):
        return self.remote.remote(unit.fn, unit.args)

    def wait_any(self, handles: list) -> list:
        return self.ray.wait(handles, num_returns=1)[0]

    def result(self, handle) -> Any:
        return self.ray.get(handle)

    def close(self) -> None:
        self.ray.shutdown()


BAR = "{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}, {postfix}]"
"""The progress bar counts work in worker-seconds, shown as a percentage, its time left and the
units."""


class WorkMeter:
    """The progress bar's count: the worker-seconds the finished and the running units have
    taken, out of those plus what the units left are expected to take. A unit's expected
    ``work`` is scaled by the ratio of actual to expected seconds of the finished units of its
    kind (of all finished units while its kind has none), so the estimate corrects itself on any
    machine and under any load; the time left is then the worker-seconds left over the rate at
    which the workers got through worker-seconds so far."""

    def __init__(self, units: list[Unit]):
        self.left = {u.key: u for u in units}
        self.taken: dict[str, list[float]] = {}  # kind -> [actual seconds, expected seconds]
        self.done_s = 0.0
        self.started: dict[str, float] = {}  # running unit -> the time.time() it started

    def start(self, unit: Unit, at: float) -> None:
        """Count ``unit``'s time in its worker from ``at`` on, until it finishes."""
        self.started[unit.key] = at

    def finish(self, unit: Unit, seconds: float) -> None:
        """Count ``unit`` as done after ``seconds`` in its worker (0 for one read here)."""
        del self.left[unit.key]
        self.started.pop(unit.key, None)
        self.done_s += seconds
        if seconds > 0 and unit.work > 0:
            actual, expected = self.taken.setdefault(unit.kind, [0.0, 0.0])
            self.taken[unit.kind] = [actual + seconds, expected + unit.work]

    def ratio(self, kind: str) -> float:
        """Actual over expected seconds for units of ``kind``: its own finished units', else all
        finished units', else 1."""
        pairs = [self.taken[kind]] if kind in self.taken else list(self.taken.values())
        actual, expected = (sum(pair[i] for pair in pairs) for i in (0, 1))
        return actual / expected if expected > 0 else 1.0

    def counts(self, now: float) -> tuple[float, float]:
        """(worker-seconds taken, worker-seconds of the whole run) at ``now``: the finished
        units' and the running units' time so far, and the rest of each unit's corrected
        expectation (none for a running unit already past it)."""
        running = {key: max(now - at, 0.0) for key, at in self.started.items()}
        taken = self.done_s + sum(running.values())
        rest = sum(max(u.work * self.ratio(u.kind) - running.get(u.key, 0.0), 0.0)
                   for u in self.left.values())  # fmt: skip
        return taken, taken + rest


def _call(fn: Callable[..., Any], args: tuple) -> tuple[Any, float, float]:
    """``fn(*args)`` with the wall-clock times it started and ended, in the worker."""
    start = time.time()
    return fn(*args), start, time.time()


def priority(units: list[Unit]) -> dict[str, tuple[int, int]]:
    """Sort keys that start first the units most others wait for (pre-trainings, the long
    units, before their many cells), so the cells that wait on them are ready early and the
    short units fill the cores at the end; otherwise the grid's order."""
    waiting_on = Counter(u.after for u in units if u.after)
    return {u.key: (-waiting_on[u.key], i) for i, u in enumerate(units)}


def _tenths(seconds: float) -> int:
    """Worker-seconds as the bar's integer count (tenths of a second), at least 1."""
    return max(round(seconds * 10), 1)


def busy_fraction(spans: dict[str, tuple[float, float]], workers: int, wall_s: float) -> float:
    """The fraction of worker-seconds spent inside units over a run of ``wall_s`` seconds."""
    return sum(end - start for start, end in spans.values()) / max(workers * wall_s, 1e-9)


def _executor(
    backend: str, workers: int, address: str | None, retries: int, modules: list[str]
) -> _InProcess | _Local | _Ray:
    """The local process pool of ``workers`` (this process for one) with ``modules`` imported,
    or the Ray instance (or the cluster at ``address``)."""
    if backend == "ray":
        return _Ray(workers, address, retries)
    return _InProcess() if workers == 1 else _Local(workers, modules)


def run_units(
    units: list[Unit],
    backend: str,
    workers: int,
    address: str | None = None,
    on_result: Callable[[Unit, Any], None] | None = None,
    desc: str = "reproduce",
    retries: int = 3,
    spans: dict[str, tuple[float, float]] | None = None,
    progress: list[tuple[float, float, float]] | None = None,
) -> dict[str, Any]:
    """Run every unit as soon as the unit it waits for is done; returns results by key. On Ray,
    a unit whose worker died is retried up to ``retries`` times, so a unit must give the same
    result when it is run again over what a killed attempt left (every unit resumes or redoes
    its own run folder). Local units start in ``priority`` order as cores free up; each unit's
    wall-clock (start, end) in its worker goes into ``spans`` when given, and after each unit
    that ran, the bar's (elapsed seconds, fraction done, estimated total seconds) into
    ``progress``: how far its estimate was from the time the run took. Units already ``done``
    are read here first; the workers (no more local ones than units to run) start only if any
    unit is left to run."""
    if backend not in BACKENDS:
        raise UserError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    results: dict[str, Any] = {}
    waiting = [u for u in units if u.done is None]
    if backend == "local":
        workers = min(workers, len(waiting))
    order, slots = priority(units), workers if backend == "local" else len(units)
    executor = None
    running: dict[Any, Unit] = {}
    spans = {} if spans is None else spans
    meter, started = WorkMeter(units), time.time()
    bar = tqdm(
        total=_tenths(meter.counts(started)[1]),
        desc=f"{desc} ({backend})",
        bar_format=BAR,
        smoothing=0,
    )  # time left from the average rate: units differ too much for a recent one

    def finish(unit: Unit, result: Any, seconds: float = 0.0) -> None:
        results[unit.key] = result
        meter.finish(unit, seconds)
        now = time.time()
        taken, total = meter.counts(now)
        bar.total = _tenths(total)
        bar.set_postfix_str(f"{len(results)}/{len(units)} units", refresh=False)
        bar.update(round(taken * 10) - bar.n)  # shows the new postfix too
        if seconds > 0 and progress is not None:
            fraction = taken / total
            progress.append((now - started, fraction, (now - started) / fraction))
        if on_result:
            on_result(unit, result)

    bar.set_postfix_str(f"0/{len(units)} units")
    try:
        for unit in units:
            if unit.done is not None:
                finish(unit, unit.done())
        while waiting or running:
            ready = [u for u in waiting if u.after is None or u.after in results]
            for unit in sorted(ready, key=lambda u: order[u.key])[: slots - len(running)]:
                if executor is None:  # started once there is a unit to run
                    modules = sorted({u.fn.__module__ for u in units})
                    executor = _executor(backend, workers, address, retries, modules)
                waiting.remove(unit)
                running[executor.submit(unit)] = unit
                if backend == "local":  # a local unit starts as it is submitted; on Ray, later
                    meter.start(unit, time.time())
            if not running:
                missing = sorted({u.after for u in waiting})
                raise UserError(f"units wait for unknown units: {', '.join(missing)}")
            for handle in executor.wait_any(list(running)):
                unit = running.pop(handle)
                result, *span = executor.result(handle)
                spans[unit.key] = tuple(span)
                finish(unit, result, span[1] - span[0])
    finally:
        bar.close()
        if executor is not None:
            executor.close()
    return results
