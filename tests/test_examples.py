"""The user examples of ``examples/``, each run as a user runs it (``python SCRIPT``; in this
process, ``run_as_script``, but for the failing run, whose own process's stderr is checked), at
toy size: import a dataset (npz and HDF5 through ``demoformer import``), then adapt a policy to
its demonstrations and act for one episode. ``examples/own_demos.py`` is run by
``tests/training/test_fewshot.py``."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import demoformer
from demoformer.config import PolicyConfig
from demoformer.data.store import read_task_file, task_file

EXAMPLES = Path(__file__).parents[1] / "examples"
ENV = os.environ | {"OMP_NUM_THREADS": "1"}


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    argv = [sys.executable, str(EXAMPLES / script), *args]
    return subprocess.run(argv, capture_output=True, text=True, env=ENV, timeout=300)


@pytest.mark.sim
def test_import_then_adapt_and_act(tmp_path, run_as_script):
    args = ["--out", str(tmp_path), "--episodes", "2", "--max-steps", "20", "--task", "reach-v3"]
    code, out, err = run_as_script(EXAMPLES / "import_dataset.py", *args)
    assert code == 0, err
    assert out.count("imported 1 demonstrations") == 2
    demos, attrs = read_task_file(task_file(tmp_path / "data", "reach-v3"))
    assert [d.seed for d in demos] == [0, 1] and attrs["expert_kind"] == "imported"

    run = tmp_path / "run"  # a tiny policy stands in for a pre-trained run
    policy = demoformer.FewShotPolicy.from_config(
        PolicyConfig(d_model=16, n_heads=2, d_ff=32, max_demo_tokens=8), seed=0
    )
    policy.adapt(demos, steps=1, task="reach-v3")
    policy.save(run)
    data = str(tmp_path / "data")
    args = ["--run", str(run), "--data", data, "--task", "reach-v3"]
    code, out, err = run_as_script(EXAMPLES / "adapt_and_act.py", *args, "--k", "2", "--steps",
                                   "2", "--max-steps", "10")  # fmt: skip
    assert code == 0, err
    assert "adapted to 2 demonstrations" in out and "reach-v3: success" in out

    done = _run("adapt_and_act.py", *args)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "holds 2 demonstrations of reach-v3, not 5" in done.stderr
