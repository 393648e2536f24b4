"""The CPU kernel cap that importing ``kw`` sets (``kw.cpu_kernel_caps``): which variables, when, and that torch
really runs the capped kernels in a process that imported ``kw`` first."""

import json
import os
import subprocess
import sys

import pytest

from kw import CPU_KERNEL_CAPS, cap_cpu_kernels, cpu_kernel_caps
from kw.errors import InputError

CAPS = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2"}


def test_x86_64_gets_the_three_caps_unless_the_user_chose():
    assert CPU_KERNEL_CAPS == CAPS
    assert cpu_kernel_caps({}, "x86_64") == CAPS
    assert cpu_kernel_caps({"KW_CPU_ISA": "avx2"}, "AMD64") == CAPS
    # a value the user set is theirs: only the others are added
    assert cpu_kernel_caps({"ATEN_CPU_CAPABILITY": "default"}, "x86_64") == {
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "MKL_CBWR": "AVX2",
    }
    assert cpu_kernel_caps({"KW_CPU_ISA": "native"}, "x86_64") == {}
    assert cpu_kernel_caps({}, "aarch64") == {}  # the variables name x86 instruction sets


def test_cap_cpu_kernels_writes_into_the_environment_it_is_given():
    env = {"MKL_CBWR": "COMPATIBLE"}
    assert cap_cpu_kernels(env, "x86_64") == {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
    assert env == {**CAPS, "MKL_CBWR": "COMPATIBLE"}


def test_an_unknown_choice_is_an_error_naming_the_variable():
    with pytest.raises(InputError, match=r"KW_CPU_ISA='avx512': must be one of avx2, native"):
        cpu_kernel_caps({"KW_CPU_ISA": "avx512"}, "x86_64")


# A child that trains a conv + norm + linear + attention-like net for three steps, one thread, and prints the
# capability ATen runs and a digest of the weights: oneDNN's convolutions and ATen's vectorised ops both show in it.
PROBE = """
import hashlib, json, os, sys
if sys.argv[1] == "kw":
    import kw
import torch
torch.manual_seed(0); torch.set_num_threads(1)
net = torch.nn.Sequential(torch.nn.Conv2d(3, 16, 3, padding=1), torch.nn.GroupNorm(4, 16), torch.nn.SiLU(),
                          torch.nn.Flatten(), torch.nn.Linear(16 * 16 * 16, 64), torch.nn.LayerNorm(64))
x = torch.randn(8, 3, 16, 16)
opt = torch.optim.AdamW(net.parameters(), 1e-3)
for _ in range(3):
    y = net(x)
    loss = (torch.softmax(y @ y.T / 8, -1) @ y).square().mean()
    opt.zero_grad(); loss.backward(); opt.step()
digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in net.parameters())).hexdigest()
print(json.dumps({"capability": torch.backends.cpu.get_cpu_capability(), "digest": digest,
                  "env": {k: os.environ.get(k) for k in %r}}))
""" % (sorted(CAPS),)


def probe(import_kw: bool, **env_changes) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in CAPS and k != "KW_CPU_ISA"}
    env.update(env_changes)
    out = subprocess.run(
        [sys.executable, "-c", PROBE, "kw" if import_kw else "bare"],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)


@pytest.mark.skipif(os.uname().machine != "x86_64", reason="the caps name x86 instruction sets")
def test_a_process_that_imports_kw_runs_the_capped_kernels():
    native = probe(False)
    capped = probe(True)
    assert capped["env"] == CAPS
    if native["capability"] in ("AVX2", "AVX512"):
        assert capped["capability"] == "AVX2"
    # the same bits as the caps set by hand before torch starts, so none of them is missed or set too late
    assert capped["digest"] == probe(False, **CAPS)["digest"]
    lifted = probe(True, KW_CPU_ISA="native")
    assert lifted["env"] == dict.fromkeys(CAPS) and lifted["capability"] == native["capability"]
    assert lifted["digest"] == native["digest"]


def test_a_bad_choice_stops_a_stage_with_one_line_naming_the_variable():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "KW_CPU_ISA": "fastest"}
    done = subprocess.run(
        [sys.executable, os.path.join(root, "stages", "keyframes.py")],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "kw: error: KW_CPU_ISA='fastest': must be one of avx2, native (avx2: the "
        "same kernels on every x86-64 CPU; native: each library's fastest)"
    ]


@pytest.mark.skipif(os.uname().machine != "x86_64", reason="the caps name x86 instruction sets")
def test_the_gap_estimator_trains_to_the_same_bytes_whatever_onednn_may_use(keyframed, tmp_path):
    """oneDNN picks its convolution kernels (and their blocking) by the CPU it finds; ``ONEDNN_MAX_CPU_ISA`` only
    stands in for two CPUs here. The real ``train_gap`` stage at smoke size, under two oneDNN caps: the same
    ``model.safetensors``, byte for byte."""
    import yaml

    from kw.tools.params import compose_params

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    params = yaml.safe_load(compose_params(["profile=smoke"], os.path.join(root, "conf")))
    weights = {}
    for isa in ("AVX2", "SSE41"):
        run = tmp_path / isa
        run.mkdir()
        (run / "params.yaml").write_text(yaml.safe_dump(params))
        env = {**os.environ, "ONEDNN_MAX_CPU_ISA": isa, "PYTHONPATH": os.path.join(root, "src")}
        subprocess.run(
            [
                sys.executable,
                os.path.join(root, "stages", "train_gap.py"),
                str(keyframed["prepared"]),
                str(keyframed["keyframes"]),
                "model",
                "checkpoints",
                "live",
            ],
            cwd=run,
            env=env,
            check=True,
            capture_output=True,
        )
        weights[isa] = (run / "model" / "model.safetensors").read_bytes()
    assert weights["AVX2"] == weights["SSE41"]
