"""The grid's scheduler: units that others wait for start first, cells run once their own unit
is done, and every unit's time in its worker is recorded (the cores' busy fraction)."""

from __future__ import annotations

import time

from demoformer.backends import Unit, busy_fraction, priority, run_units


def test_waited_for_units_start_first_and_spans_are_recorded():
    fillers = [Unit(f"filler{i}", time.sleep, (0.05,)) for i in range(4)]
    cells = [Unit(f"cell{i}", time.sleep, (0.05,), after="pretrain") for i in range(3)]
    units = [*fillers, *cells, Unit("pretrain", time.sleep, (0.3,))]
    order = priority(units)
    assert min(order, key=order.get) == "pretrain"
    spans: dict[str, tuple[float, float]] = {}
    results = run_units(units, "local", 2, spans=spans)
    assert set(results) == set(spans) == {u.key for u in units}
    # it is submitted first; the unit handed to the other worker at the same moment may still
    # start a few microseconds earlier in its own process, but no later filler can
    assert sum(spans[u.key][0] < spans["pretrain"][0] for u in fillers) <= 1
    assert all(spans[c.key][0] >= spans["pretrain"][1] for c in cells)
    wall = max(e for _, e in spans.values()) - min(s for s, _ in spans.values())
    assert 0.3 < busy_fraction(spans, 2, wall) <= 1.0


def test_the_progress_bar_counts_expected_work_not_units(monkeypatch):
    from demoformer import backends

    seen = []

    class Bar(backends.tqdm):
        def update(self, n=1):
            seen.append((n, self.total))
            return super().update(n)

    monkeypatch.setattr(backends, "tqdm", Bar)
    units = [Unit("pretrain", time.sleep, (0.0,), work=90.0),
             Unit("cell", time.sleep, (0.0,), after="pretrain", work=10.0)]  # fmt: skip
    run_units(units, "local", 1)
    assert seen == [(900, 1000), (100, 1000)]  # 90% done once the long unit is


def test_a_pretraining_weighs_as_much_as_many_cells_and_a_done_unit_nothing(tmp_path):
    from demoformer.reproduce.grid import grid
    from demoformer.reproduce.profiles import build_config

    units = grid(build_config("quick"), "data", str(tmp_path))
    pretrain = [u.work for u in units if u.fn.__name__ == "run_pretrain"]
    cells = [u.work for u in units if u.fn.__name__ == "run_cell"]
    assert len(set(pretrain)) > 1  # the LSTM's steps cost less than the transformer's
    assert 10 < min(pretrain) / max(cells) and max(pretrain) / min(cells) < 200
    done = [
        next(u for u in units if u.fn.__name__ == name) for name in ("run_pretrain", "run_cell")
    ]
    (tmp_path / done[0].key).mkdir(parents=True)
    (tmp_path / done[0].key / "model.safetensors").touch()  # a finished pre-training
    (tmp_path / done[1].key).mkdir(parents=True)
    (tmp_path / done[1].key / "eval.json").touch()  # an evaluated cell
    again = {u.key: u.work for u in grid(build_config("quick"), "data", str(tmp_path))}
    assert [again[u.key] for u in done] == [0.0, 0.0] and sum(again.values()) > 0


def test_done_units_are_read_here_and_workers_start_only_for_the_units_left(monkeypatch):
    from demoformer import backends

    started, seen = [], []
    real = backends._executor

    def executor(backend, workers, *rest):
        started.append(workers)
        return real(backend, workers, *rest)

    def on_result(unit, result):
        seen.append((unit.key, result))

    monkeypatch.setattr(backends, "_executor", executor)
    done = [
        Unit("pretrain", time.sleep, (9.0,), done=lambda: "folder"),
        Unit("cell0", time.sleep, (9.0,), after="pretrain", done=lambda: {"row": 0}),
    ]  # a worker running them would sleep 9 s: they are read here instead
    assert run_units(done, "local", 4, on_result=on_result) == dict(seen)
    assert seen == [("pretrain", "folder"), ("cell0", {"row": 0})] and started == []
    left = Unit("cell1", abs, (-1,), after="pretrain")
    assert run_units([*done, left], "local", 4) == {**dict(seen), "cell1": 1}
    assert started == [1]  # one worker for the one unit left, not four
