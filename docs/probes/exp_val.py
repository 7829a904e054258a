"""Pre-train (quick profile + overrides) and evaluate K-shot cells on validation (and, for
calibration only, test) tasks. Usage: exp_val.py OUT DATA SETTING INIT:ARCH SEEDS KS EPISODES [FIELD=VALUE ...]"""
import json, sys
from pathlib import Path
from demoformer.experiments import run_cell, run_pretrain
from demoformer.profiles import plan, resolve_profile

out, data, setting, arm, seeds, ks, episodes = sys.argv[1:8]
init, arch = arm.split(":")
prof = resolve_profile("quick", [f"episodes={episodes}", "max_steps=500", *sys.argv[8:]], setting)
p = plan(prof)[0]
rows = []
for seed in map(int, seeds.split(",")):
    if init != "random":
        run_pretrain(prof, data, out, p, "multitask" if init == "multitask-noft" else init, arch, seed)
    for k in map(int, ks.split(",")):
        for task in (*p.validation, *p.test[:2]):
            r = run_cell(prof, data, out, setting, init, arch, k, seed, task)
            r["role"] = "validation" if task in p.validation else "test"
            rows.append(r)
            print(json.dumps(r), flush=True)
Path(out, "rows.json").write_text(json.dumps(rows))
