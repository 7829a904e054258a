"""Parallel evaluation: batches of episodes (fixed by episode index) handed out by a shared
counter to this process and spawned workers, so results never depend on the number of workers."""

from __future__ import annotations

import multiprocessing
import queue
from contextlib import contextmanager

import torch

from demoformer.envs.factory import make_envs
from demoformer.evaluation.finetuned import load_run
from demoformer.evaluation.rollout import add_stats, rollout


@contextmanager
def torch_threads(n: int):
    """Use ``n`` torch threads meanwhile (a step's tensors are tiny: more threads only wait)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _drain(policy, batches: list[list[int]], counter, task: str, on_done=None, **kwargs):
    """Run the batches whose indices the shared ``counter`` hands out until none is left; one
    set of environments serves them all. Returns (batch index, records, stats) triples."""
    done, envs = [], None
    while True:
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        if index >= len(batches):
            return done
        seeds = batches[index]
        if envs is None or len(envs) < len(seeds):
            envs = make_envs(task, len(seeds))
        stats: dict[str, float] = {}
        records = rollout(policy, task, seeds=seeds, envs=envs[: len(seeds)], on_done=on_done,
                          stats=stats, **kwargs)  # fmt: skip
        done.append((index, records, stats))


_COUNTER = None


def _init_worker(counter) -> None:
    """Pool initializer: keep the shared batch counter, use one torch thread."""
    global _COUNTER
    _COUNTER = counter
    torch.set_num_threads(1)


def _worker(source, device: str, batches: list[list[int]], kwargs: dict):
    """Worker entry point: load the run's policy (or take the pickled one) and drain batches."""
    policy = load_run(source, device)[0] if isinstance(source, str) else source
    return _drain(policy, batches, _COUNTER, **kwargs)


def run_batches(policy, batches: list[list[int]], workers: int = 1, source=None, device="cpu",
                on_done=None, **kwargs) -> tuple[list[dict], dict]:  # fmt: skip
    """Records of every batch of seeds (in batch order) and summed timing stats. With workers > 1,
    this process and ``workers - 1`` spawned ones (given ``source``: a run folder, else the
    pickled policy) take the batches in turn; this one never waits for a worker still starting."""
    ctx = multiprocessing.get_context("spawn")
    counter, arrived = ctx.Value("q", 0), queue.Queue()
    helpers = min(workers, len(batches)) - 1
    pool = ctx.Pool(helpers, _init_worker, (counter,)) if helpers > 0 else None
    try:
        args = (source if source is not None else policy, device, batches, kwargs)
        for _ in range(helpers):
            pool.apply_async(_worker, args, callback=arrived.put, error_callback=arrived.put)
        with torch_threads(1):
            done = _drain(policy, batches, counter, on_done=on_done, **kwargs)
        while len(done) < len(batches):
            part = arrived.get()
            if isinstance(part, BaseException):
                raise part
            done += part
            if on_done:
                on_done(sum(len(records) for _, records, _ in part))
    finally:
        if pool is not None:
            pool.terminate()
    records, stats = [], {}
    for _, part, part_stats in sorted(done, key=lambda item: item[0]):
        records += part
        add_stats(stats, part_stats)
    return records, stats
