"""Parallel evaluation: batches of episodes (fixed by episode index) handed out by a shared
counter to this process and pool workers, so results never depend on the number of workers. The
pool starts once per process (forked from a server that has imported torch and MuJoCo already)
and serves every evaluation after the first."""

from __future__ import annotations

import atexit
import multiprocessing
import queue
from contextlib import contextmanager

import torch

from demoformer.data.store import Demo
from demoformer.envs.factory import make_envs
from demoformer.evaluation.finetuned import load_run
from demoformer.evaluation.rollout import RolloutSpec, add_stats, rollout
from demoformer.io.process import die_with_parent, worker_context


@contextmanager
def torch_threads(n: int):
    """Use ``n`` torch threads meanwhile (a step's tensors are tiny: more threads only wait)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _drain(policy, batches: list[list[int]], counter, generation: int, task: str,
           demos: list[Demo], spec: RolloutSpec, on_done=None):  # fmt: skip
    """Run the batches whose indices the shared ``counter`` (generation, next batch) hands out
    until none is left, or the evaluation of ``generation`` is over; one set of environments
    serves them all. Returns (batch index, records, stats) triples."""
    done, envs = [], None
    while True:
        with counter.get_lock():
            if counter[0] != generation:
                return done
            index = counter[1]
            counter[1] += 1
        if index >= len(batches):
            return done
        seeds = batches[index]
        if envs is None or len(envs) < len(seeds):
            envs = make_envs(task, len(seeds))
        stats: dict[str, float] = {}
        records = rollout(policy, task, demos, seeds, spec, envs=envs[: len(seeds)],
                          on_done=on_done, stats=stats)  # fmt: skip
        done.append((index, records, stats))


_COUNTER = None
_POOL: dict = {}
"""This process's worker pool: ``pool``, its shared ``counter`` and its ``size``."""


def _init_worker(counter) -> None:
    """Pool initializer: keep the shared batch counter, use one torch thread, and end with
    the evaluation that started the pool."""
    global _COUNTER
    die_with_parent()
    _COUNTER = counter
    torch.set_num_threads(1)


def _worker(source, device: str, batches: list[list[int]], generation: int, task: str,
            demos: list[Demo], spec: RolloutSpec):  # fmt: skip
    """Worker entry point: load the run's policy (or take the pickled one) and drain batches."""
    with _COUNTER.get_lock():
        if _COUNTER[0] != generation:
            return []
    policy = load_run(source, device)[0] if isinstance(source, str) else source
    return _drain(policy, batches, _COUNTER, generation, task, demos, spec)


def _close_pool() -> None:
    """Stop this process's worker pool, if any."""
    if _POOL:
        _POOL.pop("pool").terminate()
        _POOL.clear()


def worker_pool(helpers: int):
    """The pool of at least ``helpers`` workers and its counter, started on first use: workers
    are forked from a server process that has imported this module (torch, MuJoCo, Meta-World)
    once, where the platform has one (else spawned)."""
    if _POOL.get("size", 0) < helpers:
        _close_pool()
        ctx = worker_context([__name__])
        counter = ctx.Array("q", 2)
        _POOL.update(pool=ctx.Pool(helpers, _init_worker, (counter,)), counter=counter,
                     size=helpers)  # fmt: skip
    return _POOL["pool"], _POOL["counter"]


atexit.register(_close_pool)


def run_batches(policy, batches: list[list[int]], task: str, demos: list[Demo], spec: RolloutSpec,
                workers: int = 1, source=None, device="cpu",
                on_done=None) -> tuple[list[dict], dict]:  # fmt: skip
    """Records of every batch of seeds (in batch order) of ``task``'s episodes, run as ``spec``
    says, conditioned on ``demos``, and summed timing stats. With workers > 1,
    this process and ``workers - 1`` pool workers (given ``source``: a run folder, else the
    pickled policy) take the batches in turn; this one never waits for a worker still starting,
    and a worker that starts after the last batch was taken returns at once."""
    helpers = min(workers, len(batches)) - 1
    pool, counter = worker_pool(helpers) if helpers > 0 else (None, multiprocessing.Array("q", 2))
    arrived = queue.Queue()
    with counter.get_lock():
        generation = counter[0] = counter[0] + 1
        counter[1] = 0
    ok = False
    try:
        args = (source if source is not None else policy, device, batches, generation, task,
                demos, spec)  # fmt: skip
        for _ in range(helpers):
            pool.apply_async(_worker, args, callback=arrived.put, error_callback=arrived.put)
        with torch_threads(1):
            done = _drain(policy, batches, counter, generation, task, demos, spec, on_done)
        while len(done) < len(batches):
            part = arrived.get()
            if isinstance(part, BaseException):
                raise part
            done += part
            if on_done:
                on_done(sum(len(records) for _, records, _ in part))
        ok = True
    finally:
        with counter.get_lock():
            counter[0] += 1  # this evaluation is over: a helper starting late takes nothing
        if not ok:
            _close_pool()
    records, stats = [], {}
    for _, part, part_stats in sorted(done, key=lambda item: item[0]):
        records += part
        add_stats(stats, part_stats)
    return records, stats
