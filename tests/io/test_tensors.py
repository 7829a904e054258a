"""safetensors files are written the same way every time: equal weights give equal bytes."""

from __future__ import annotations

import json
import subprocess
import sys

import safetensors.torch
import torch

from demoformer.io.tensors import load_tensors, read_tensor_metadata, save_tensors_atomic

SAVE = """
import torch
from demoformer.io.tensors import save_tensors_atomic
meta = {{name: name * 3 for name in ("format", "policy_config", "info", "spec", "zeta", "alpha")}}
save_tensors_atomic({path!r}, {{"w": torch.arange(6.0).reshape(2, 3), "b": torch.ones(2)}}, meta)
"""
"""Saves two tensors with six metadata keys (720 orders) to ``path``."""


def test_equal_tensors_and_metadata_give_equal_bytes_in_every_process(tmp_path):
    here, there = tmp_path / "here.safetensors", tmp_path / "there.safetensors"
    exec(SAVE.format(path=str(here)), {})
    subprocess.run([sys.executable, "-c", SAVE.format(path=str(there))], check=True)
    blob = here.read_bytes()
    assert blob == there.read_bytes()  # another process, another hash order
    header = json.loads(blob[8 : 8 + int.from_bytes(blob[:8], "little")])
    assert list(header["__metadata__"]) == sorted(header["__metadata__"])
    assert read_tensor_metadata(here)["policy_config"] == "policy_config" * 3
    tensors = load_tensors(here)
    assert torch.equal(tensors["w"], torch.arange(6.0).reshape(2, 3))
    assert torch.equal(tensors["b"], torch.ones(2))


def test_a_file_without_metadata_is_written_as_safetensors_writes_it(tmp_path):
    tensors = {"w": torch.zeros(3)}
    save_tensors_atomic(tmp_path / "a.safetensors", tensors)
    assert (tmp_path / "a.safetensors").read_bytes() == safetensors.torch.save(tensors)
