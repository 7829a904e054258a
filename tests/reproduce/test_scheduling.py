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


def test_the_work_meter_corrects_each_kinds_expected_work_by_its_finished_units():
    from demoformer.backends import WorkMeter

    # the priors say a pre-training is 10x a cell; on this machine it takes 40x
    pretrain = [Unit(f"p{i}", print, (), work=10.0, kind="pretrain") for i in range(2)]
    cells = [Unit(f"c{i}", print, (), work=1.0, kind="cell") for i in range(8)]
    meter = WorkMeter([*pretrain, *cells])
    assert meter.counts(0.0)[1] == 28.0  # nothing finished: the priors as they are
    meter.finish(cells[0], 2.0)  # a cell took 2 s: every expectation doubles
    assert meter.ratio("pretrain") == meter.ratio("cell") == 2.0
    assert meter.counts(0.0)[1] == 2.0 + 2 * 20.0 + 7 * 2.0
    meter.finish(pretrain[0], 80.0)  # the pre-trainings now by their own kind
    assert (meter.ratio("pretrain"), meter.ratio("cell")) == (8.0, 2.0)
    assert meter.counts(0.0)[1] == 82.0 + 80.0 + 7 * 2.0  # the true total: 2 x 80 s and 8 x 2 s
    meter.finish(cells[1], 0.0)  # read from its folder: it tells nothing of the machine
    assert meter.ratio("cell") == 2.0 and meter.counts(0.0)[1] == 82.0 + 80.0 + 6 * 2.0
    meter.start(pretrain[1], at=100.0)  # the other pre-training runs from t = 100 s
    assert meter.counts(130.0) == (82.0 + 30.0, 82.0 + 80.0 + 6 * 2.0)  # 30 s of its 80 taken
    assert meter.counts(190.0) == (82.0 + 90.0, 82.0 + 90.0 + 6 * 2.0)  # past 80 s: ends now


def test_the_progress_bar_counts_worker_seconds_and_records_its_estimates(monkeypatch):
    from demoformer import backends

    seen = []

    class Bar(backends.tqdm):
        def update(self, n=1):
            seen.append((self.n + n, self.total))
            return super().update(n)

    monkeypatch.setattr(backends, "tqdm", Bar)
    units = [Unit("pretrain", time.sleep, (0.2,), work=1.0, kind="pretrain"),
             Unit("cell", time.sleep, (0.05,), after="pretrain", work=1.0, kind="cell"),
             Unit("read", time.sleep, (9.0,), work=0.0, done=lambda: None)]  # fmt: skip
    progress: list[tuple[float, float, float]] = []
    spans: dict[str, tuple[float, float]] = {}
    run_units(units, "local", 1, spans=spans, progress=progress)
    taken = sum(end - start for start, end in spans.values())
    assert seen[0] == (0, 20)  # the unit read here took nothing and adds nothing
    assert abs(seen[1][0] / 10 - (spans["pretrain"][1] - spans["pretrain"][0])) <= 0.1
    assert seen[-1][0] == seen[-1][1] == round(taken * 10)  # all done: count equals total
    assert len(progress) == 2 and progress[-1][1] == 1.0  # one point per unit that ran
    assert progress[-1][2] == progress[-1][0]  # done: the estimated total is the elapsed time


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


def test_validating_by_success_weighs_its_episodes_at_evaluations_step_limit(tmp_path):
    from demoformer.reproduce.grid import grid
    from demoformer.reproduce.profiles import build_config

    def pretrain_work(**overrides):
        config = build_config("quick", overrides)
        return max(u.work for u in grid(config, "data", str(tmp_path)) if u.kind != "cell")

    by_loss = pretrain_work()
    by_success = pretrain_work(**{"pretrain.validation.criterion": "success"})
    longer = pretrain_work(**{"pretrain.validation.criterion": "success", "eval.max_steps": 500})
    assert by_loss < by_success < longer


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


def test_the_progress_study_gives_the_estimate_at_each_tenth_and_the_worst_factor(
    tmp_path, run_as_script
):
    import json
    from pathlib import Path

    # estimates of the 100 s run: 2x too long at 5%, 1.25x at 20%, right from 50% on
    points = [[5, 0.05, 200], [20, 0.2, 125], [50, 0.5, 100], [100, 1.0, 100]]
    (tmp_path / "reproduce.json").write_text(json.dumps({"progress": points}))
    script = Path(__file__).parents[2] / "studies" / "progress.py"
    code, out, err = run_as_script(script, str(tmp_path))
    assert code == 0, err
    assert "| 20% | 0.3 min | 2.1 min | 1.25 |" in out
    assert json.loads(out.splitlines()[-1])["worst_factor"] == 1.25  # 5% is before 10%
    code, out, err = run_as_script(script, str(tmp_path), "--from", "0")
    assert json.loads(out.splitlines()[-1])["worst_factor"] == 2.0
    code, _, err = run_as_script(script, str(tmp_path / "none"))
    assert code == 2 and err.count("\n") == 1 and "reproduce.json: not found" in err
