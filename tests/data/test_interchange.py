"""Demonstrations in and out: Minari export and import (a round trip keeps arrays and seeds),
a user's own npz / HDF5 episodes, and bad inputs refused before anything is written."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from demoformer.cli import main
from demoformer.data.store import read_task_file, task_file, write_task_file
from demoformer.envs.seeds import IMPORTED_SEED_BASE, eval_seed

RNG = np.random.default_rng(0)


def episodes(n: int = 2, steps: int = 5) -> dict[str, np.ndarray]:
    """Arrays of ``n`` random episodes in the npz layout (obs_I, actions_I)."""
    out = {}
    for i in range(n):
        out[f"obs_{i}"] = RNG.normal(size=(steps + i, 39)).astype(np.float32)
        out[f"actions_{i}"] = RNG.uniform(-1, 1, size=(steps + i, 4)).astype(np.float32)
    return out


def run(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.mark.sim
def test_collect_export_import_round_trip(small_data, tmp_path, monkeypatch):
    import minari

    root, back = tmp_path / "minari", tmp_path / "back"
    assert run("export", small_data, "--out", root, "--tasks", "reach-v3,push-v3") == 0
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    dataset = minari.load_dataset("demoformer/reach-v3/scripted-v0")
    demos, attrs = read_task_file(task_file(small_data, "reach-v3"))
    assert dataset.total_episodes == len(demos)
    env = dataset.recover_environment()
    episode = next(dataset.iterate_episodes([0]))
    seed = next(iter(dataset.storage.get_episode_metadata([0])))["seed"]
    assert seed == demos[0].seed
    assert np.array_equal(env.reset(seed=seed)[0], episode.observations[0])
    assert '"expert_kind": "scripted"' in dataset.storage.metadata["demoformer"]
    assert '"action_noise": 0.0' in dataset.storage.metadata["demoformer"]
    assert run("import", root / "demoformer/reach-v3/scripted-v0", "--format", "minari",
               "--task", "reach-v3", "--out", back) == 0  # fmt: skip
    again, new_attrs = read_task_file(task_file(back, "reach-v3"))
    assert [d.seed for d in again] == [d.seed for d in demos]
    for a, b in zip(demos, again, strict=True):
        assert np.array_equal(a.obs, b.obs) and np.array_equal(a.actions, b.actions)
        assert np.array_equal(a.rewards, b.rewards)
    assert new_attrs["expert_kind"] == "imported"
    assert new_attrs["sources"][0]["exported_from"]["expert_kind"] == "scripted"
    assert new_attrs["sources"][0]["exported_from"]["action_noise"] == 0.0
    assert run("export", small_data, "--out", root, "--tasks", "reach-v3") == 2  # exists


def test_npz_import_records_seeds_origin_and_tops_up(tmp_path):
    src, out = tmp_path / "mine.npz", tmp_path / "data"
    np.savez(src, **episodes(3))
    assert run("import", src, "--task", "push-v3", "--out", out) == 0
    demos, attrs = read_task_file(task_file(out, "push-v3"))
    assert [d.seed for d in demos] == [IMPORTED_SEED_BASE + i for i in range(3)]
    assert attrs["expert_kind"] == "imported" and attrs["expert_id"] == "mine.npz"
    assert attrs["sources"][0]["format"] == "npz" and len(attrs["sources"][0]["sha256"]) == 64
    np.savez(src, **episodes(1), seed_0=np.int64(7))
    assert run("import", src, "--task", "push-v3", "--out", out) == 0
    demos, attrs = read_task_file(task_file(out, "push-v3"))
    assert sorted(d.seed for d in demos) == [7, *(IMPORTED_SEED_BASE + i for i in range(3))]
    assert len(attrs["sources"]) == 2
    # another origin is refused; so is a seed already held
    assert run("import", src, "--task", "push-v3", "--out", out, "--origin", "lab-b") == 2
    assert run("import", src, "--task", "push-v3", "--out", out) == 2


def test_hdf5_layout_import(tmp_path):
    src, out = tmp_path / "mine.h5", tmp_path / "data"
    arrays = episodes(2)
    with h5py.File(src, "w") as f:
        for i in range(2):
            g = f.create_group(f"ep{i}")
            g["obs"], g["actions"] = arrays[f"obs_{i}"], arrays[f"actions_{i}"]
            g["rewards"] = np.ones(len(arrays[f"obs_{i}"]), np.float32)
            g.attrs["seed"] = 100 + i
    assert run("import", src, "--format", "hdf5", "--task", "reach", "--out", out) == 0
    demos, _ = read_task_file(task_file(out, "reach-v3"))
    assert [d.seed for d in demos] == [100, 101] and demos[0].rewards.sum() == len(demos[0].obs)
    assert np.array_equal(demos[1].obs, arrays["obs_1"])


def _bad(name: str, arrays: dict) -> dict:
    arrays = dict(arrays)
    if name == "shape":
        arrays["obs_1"] = arrays["obs_1"][:, :38]
    elif name == "nan":
        arrays["obs_1"][2, 3] = np.nan
    elif name == "range":
        arrays["actions_1"][0, 0] = 1.5
    elif name == "empty":
        arrays["obs_1"], arrays["actions_1"] = np.zeros((0, 39), np.float32), np.zeros((0, 4))
    elif name == "dtype":
        arrays["actions_1"] = arrays["actions_1"].astype(np.int64)
    elif name == "long":
        arrays["obs_1"], arrays["actions_1"] = np.zeros((501, 39)), np.zeros((501, 4))
    elif name == "eval-seed":
        arrays["seed_1"] = np.int64(eval_seed(0, 3))
    return arrays


@pytest.mark.parametrize("name", ["shape", "nan", "range", "empty", "dtype", "long", "eval-seed"])
def test_bad_episodes_name_the_episode_and_write_nothing(tmp_path, capsys, name):
    src, out = tmp_path / "mine.npz", tmp_path / "data"
    np.savez(src, **_bad(name, episodes(2)))
    assert run("import", src, "--task", "push-v3", "--out", out) == 2
    err = capsys.readouterr().err.strip()
    assert "episode 1" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_unknown_task_truncated_file_and_existing_expert_file_leave_no_trace(tmp_path, capsys):
    src, out = tmp_path / "mine.npz", tmp_path / "data"
    np.savez(src, **episodes(2))
    assert run("import", src, "--task", "pusj-v3", "--out", out) == 2
    assert "unknown task" in capsys.readouterr().err and not out.exists()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    assert run("import", cut, "--task", "push-v3", "--out", out) == 2
    assert "not a readable npz" in capsys.readouterr().err and not out.exists()
    h5 = tmp_path / "cut.h5"
    h5.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)
    assert run("import", h5, "--format", "hdf5", "--task", "push-v3", "--out", out) == 2
    assert not out.exists()
    out.mkdir()
    collected = task_file(out, "push-v3")
    demo = read_task_file_demo(tmp_path)
    write_task_file(collected, "push-v3", [demo], {"expert_kind": "scripted", "expert": "x"})
    before = collected.read_bytes()
    assert run("import", src, "--task", "push-v3", "--out", out) == 2
    assert "another origin" in capsys.readouterr().err
    assert collected.read_bytes() == before and sorted(p.name for p in out.iterdir()) == [
        "push-v3.hdf5"
    ]


def read_task_file_demo(tmp_path):
    """One demonstration made by importing a tiny npz (no simulator needed)."""
    src, data = tmp_path / "one.npz", tmp_path / "one"
    np.savez(src, **episodes(1))
    assert run("import", src, "--task", "push-v3", "--out", data) == 0
    return read_task_file(task_file(data, "push-v3"))[0][0]
