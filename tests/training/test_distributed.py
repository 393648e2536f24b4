"""`accelerate launch` with 2 CPU processes: the loop shards each global batch by rank and averages gradients,
so 2 processes end where 1 process does (same global batch, same seeds)."""

import subprocess
import sys

import torch
from safetensors.torch import load_file

from conftest import REPO

SCRIPT = REPO / "tests" / "training" / "distributed_fit.py"


def test_two_cpu_processes_match_one(tmp_path):
    one = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "one.safetensors"), str(tmp_path / "c1")],
                         capture_output=True, text=True, timeout=300)
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run([sys.executable, "-m", "accelerate.commands.launch", "--config_file",
                          str(REPO / "conf" / "accelerate" / "cpu_2proc.yaml"), str(SCRIPT),
                          str(tmp_path / "two.safetensors"), str(tmp_path / "c2")],
                         capture_output=True, text=True, timeout=300)
    assert two.returncode == 0, two.stderr[-3000:]
    a, b = load_file(tmp_path / "one.safetensors"), load_file(tmp_path / "two.safetensors")
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-5), (key, a[key], b[key])
    assert sorted(p.name for p in (tmp_path / "c2").iterdir()) == ["step_10", "step_5"]
