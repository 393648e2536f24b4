"""`accelerate launch` with 2 CPU processes: the loop shards each global batch by rank and averages gradients,
so 2 processes end where 1 process does (same global batch, same seeds)."""

import subprocess
import sys

import torch
from safetensors.torch import load_file

from conftest import REPO

SCRIPT = REPO / "tests" / "training" / "distributed_fit.py"


def test_two_cpu_processes_match_one(tmp_path):
    one = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "one.safetensors"), str(tmp_path / "c1")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run(
        [
            sys.executable,
            "-m",
            "accelerate.commands.launch",
            "--config_file",
            str(REPO / "conf" / "accelerate" / "cpu_2proc.yaml"),
            str(SCRIPT),
            str(tmp_path / "two.safetensors"),
            str(tmp_path / "c2"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert two.returncode == 0, two.stderr[-3000:]
    a, b = load_file(tmp_path / "one.safetensors"), load_file(tmp_path / "two.safetensors")
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-5), (key, a[key], b[key])
    assert sorted(p.name for p in (tmp_path / "c2").iterdir()) == ["step_10", "step_5"]


def test_two_cpu_processes_resume_where_they_stopped(tmp_path):
    """Killed after step 7 under 2 processes, a rerun resumes from the step-5 checkpoint and ends with the weights of
    the uninterrupted 2-process run (what launch=cpu_2proc relies on for a training stage's resume)."""
    launch = [
        sys.executable,
        "-m",
        "accelerate.commands.launch",
        "--config_file",
        str(REPO / "conf" / "accelerate" / "cpu_2proc.yaml"),
        str(SCRIPT),
    ]

    def go(*args):
        proc = subprocess.run(launch + [str(a) for a in args], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return proc

    go(tmp_path / "whole.safetensors", tmp_path / "c1")
    go(tmp_path / "part.safetensors", tmp_path / "c2", 1, 7)  # "killed" after step 7
    assert "resumed_from=5 steps=10" in go(tmp_path / "resumed.safetensors", tmp_path / "c2").stdout
    whole, resumed = (load_file(tmp_path / f"{n}.safetensors") for n in ("whole", "resumed"))
    for key in whole:
        assert torch.equal(whole[key], resumed[key]), key


def test_deepspeed_zero2_starts_from_the_loop_config_and_resumes(tmp_path):
    """conf/accelerate/deepspeed_zero2.yaml as a user launches it (one CPU process here: accelerate counts a CPU-only
    DeepSpeed run as one process whatever --num_processes says, so the multi-GPU run is benchmarks/gpu_check.sh's).
    Its micro-batch and accumulation come from the loop config (grad_accum 2, batch 8: micro 4), and it trains what
    the plain loop trains, and resumes exactly."""
    launch = [
        sys.executable,
        "-m",
        "accelerate.commands.launch",
        "--config_file",
        str(REPO / "conf" / "accelerate" / "deepspeed_zero2.yaml"),
        "--num_processes",
        "1",
        "--mixed_precision",
        "no",
        str(SCRIPT),
    ]

    def go(*args, deepspeed=True):
        proc = subprocess.run(
            (launch if deepspeed else [sys.executable, str(SCRIPT)]) + [str(a) for a in args],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        return proc

    go(tmp_path / "plain.safetensors", tmp_path / "c0", 2, deepspeed=False)
    whole = go(tmp_path / "zero2.safetensors", tmp_path / "c1", 2)
    assert "DeepSpeed ZeRO-2" in whole.stderr and "'train_micro_batch_size_per_gpu': 4" in whole.stderr
    assert "'gradient_accumulation_steps': 2" in whole.stderr and "'train_batch_size': 8" in whole.stderr
    assert (tmp_path / "c1" / "step_10" / "state" / "zero_to_fp32.py").is_file()  # a DeepSpeed checkpoint
    go(tmp_path / "part.safetensors", tmp_path / "c2", 2, 7)  # "killed" after step 7
    resumed = go(tmp_path / "resumed.safetensors", tmp_path / "c2", 2)
    assert "resumed_from=5 steps=10" in resumed.stdout
    plain, zero2, again = (load_file(tmp_path / f"{n}.safetensors") for n in ("plain", "zero2", "resumed"))
    for key in plain:
        assert torch.allclose(plain[key], zero2[key], atol=1e-6), (key, plain[key], zero2[key])
        assert torch.equal(zero2[key], again[key]), key
