"""The statistics of the studies on validation tasks: ranks, Spearman's coefficient and the
pooled success of a study's cells."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from demoformer.reproduce.comparisons import across_seeds
from demoformer.reproduce.studies import pooled_success, ranks, spearman, spearman_interval


def test_ranks_share_ties():
    assert ranks([3.0, 1.0, 1.0, 2.0]).tolist() == [4.0, 1.5, 1.5, 3.0]


@settings(max_examples=40, deadline=None)  # no deadline: the machine may be busy
@given(st.lists(st.integers(-1000, 1000), min_size=3, max_size=12, unique=True))
def test_spearman_is_one_for_any_increasing_map(xs):
    assert math.isclose(spearman(xs, [x**3 + 5 for x in xs]), 1.0)
    assert math.isclose(spearman(xs, [-x for x in xs]), -1.0)


def test_spearman_is_nan_without_spread():
    assert math.isnan(spearman([1.0, 2.0, 3.0], [0.5, 0.5, 0.5]))


def test_spearman_matches_pearson_of_ranks():
    x, y = [0.1, 0.4, 0.2, 0.9, 0.5], [1.0, 3.0, 2.0, 4.0, 1.0]
    expected = np.corrcoef(ranks(x), ranks(y))[0, 1]
    assert math.isclose(spearman(x, y), expected)
    assert 0 < spearman(x, y) < 1


def test_pooled_success_weights_cells_by_episodes():
    rows = [dict(success_rate=1.0, episodes=10), dict(success_rate=0.5, episodes=30)]
    pooled = pooled_success(rows)
    assert pooled["episodes"] == 40
    assert math.isclose(pooled["success"], 25 / 40)
    assert pooled["ci_low"] < 25 / 40 < pooled["ci_high"]


def test_spearman_interval_holds_rho_and_narrows_with_more_runs():
    low, high = spearman_interval(0.5, 12)
    assert -1 < low < 0.5 < high < 1
    wide, narrow = spearman_interval(0.5, 8), spearman_interval(0.5, 100)
    assert wide[1] - wide[0] > high - low > narrow[1] - narrow[0]
    assert all(math.isnan(v) for v in spearman_interval(0.5, 3) + spearman_interval(math.nan, 9))


def test_lever_table_pairs_a_lever_with_the_base_episode_by_episode(tmp_path, run_as_script):
    import json
    from pathlib import Path

    def study(name: str, wins: dict[str, int], seed: int = 0) -> Path:
        for task, n in wins.items():
            cell = tmp_path / name / f"cells/s/reptile-transformer/k5/seed{seed}" / task
            cell.mkdir(parents=True)
            episodes = [{"episode": i, "success": i < n} for i in range(20)]
            (cell / "eval.json").write_text(json.dumps({"per_episode": episodes}))
        return tmp_path / name

    base, lever = study("base", {"a-v3": 5, "b-v3": 10}), study("lever", {"a-v3": 20, "b-v3": 10})
    script = Path(__file__).parents[2] / "studies" / "lever_table.py"
    out = tmp_path / "levers.json"
    code, _, err = run_as_script(script, str(base), str(lever), "--json", str(out))
    assert code == 0, err
    rows = {r["task"]: r for r in json.loads(out.read_text())["levers"]["lever"]}
    assert rows["a-v3"]["difference"]["mean"] == 0.75 and rows["a-v3"]["verdict"] == "A > B"
    assert rows["b-v3"]["difference"]["mean"] == 0.0 and rows["pooled"]["difference"]["n"] == 40
    pooled = rows["pooled"]
    assert pooled["per_seed"] == {"0": 0.375} and pooled["across_seeds"]["seeds"] == 1
    base1, lever1 = study("base1", {"a-v3": 5}, seed=1), study("lever1", {"a-v3": 10}, seed=1)
    joined = [f"{base}+{base1}", f"{lever}+{lever1}"]
    code, _, err = run_as_script(script, *joined, "--json", str(out))
    assert code == 0, err
    pooled = json.loads(out.read_text())["levers"]["lever+lever1"][-1]
    assert pooled["per_seed"] == {"0": 0.375, "1": 0.25} and pooled["difference"]["n"] == 60
    assert pooled["across_seeds"]["mean"] == 0.3125 and pooled["across_seeds"]["seeds"] == 2
    code, _, err = run_as_script(script, f"{base}+{base}", str(lever), "--json", str(out))
    assert code == 2 and "repeats seeds" in err


def test_across_seeds_is_a_student_t_interval_over_the_seeds():
    d = across_seeds([0.75, 0.25])  # mean 0.5, standard error 0.25, t(0.975, 1) = 12.706
    assert math.isclose(d["mean"], 0.5) and d["seeds"] == 2
    assert math.isclose(d["low"], 0.5 - 12.7062 * 0.25, rel_tol=1e-4)
    assert math.isclose(d["high"], 0.5 + 12.7062 * 0.25, rel_tol=1e-4)
    assert math.isnan(across_seeds([0.3])["low"]) and across_seeds([0.3])["mean"] == 0.3


def test_scaling_pairs_each_claim_over_the_episodes_both_arms_ran(tmp_path, monkeypatch):
    import importlib.util
    import json
    import sys
    from pathlib import Path

    from demoformer.reproduce.results import cell_dir

    script = Path(__file__).parents[2] / "studies" / "scaling.py"
    spec = importlib.util.spec_from_file_location("scaling_study", script)
    scaling = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "scaling_study", scaling)
    spec.loader.exec_module(scaling)
    wins = {"reptile-transformer": [1, 1, 1, 0], "reptile-lstm": [1, 0, 0, 0]}
    rows, where = [], {}
    for arm, successes in wins.items():
        init, arch = arm.split("-")
        run = cell_dir(tmp_path / "steps8000", "push-to-pick-place", init, arch, 5, 0, "hammer-v3")
        run.mkdir(parents=True)
        records = [{"episode": i, "success": bool(s)} for i, s in enumerate(successes)]
        (run / "eval.json").write_text(json.dumps({"per_episode": records}))
        tag = f"steps8000/push-to-pick-place/{arm}/"
        rows.append(dict(key=tag + "k5", setting="push-to-pick-place", init=init, arch=arch,
                         k=5, seed=0, task="hammer-v3"))  # fmt: skip
        where["steps", 8000, "push-to-pick-place", init, arch] = (str(tmp_path / "steps8000"),
                                                                  tag, 1.0)  # fmt: skip
    [claim] = scaling.claims(rows, where, k=5)  # the Multi-Task arm did not run: one claim
    assert claim["point"] == "steps=8000 push-to-pick-place" and claim["n"] == 4
    assert (claim["a"], claim["b"]) == ("reptile:transformer", "reptile:lstm")
    assert math.isclose(claim["mean"], 0.5) and 0 < claim["high"] and claim["low"] <= 0.5
