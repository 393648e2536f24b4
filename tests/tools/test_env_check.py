"""The set-up check of torch + torchvision: absent or matching passes, a build that does not import is refused."""

import os
import subprocess
import sys


def _check(tmp_path, torchvision_init=None):
    env = dict(os.environ)
    if torchvision_init is not None:  # a stand-in torchvision package first on the path
        (tmp_path / "torchvision").mkdir()
        (tmp_path / "torchvision" / "__init__.py").write_text(torchvision_init)
        env["PYTHONPATH"] = f"{tmp_path}{os.pathsep}{env.get('PYTHONPATH', '')}"
    return subprocess.run([sys.executable, "-m", "kw.tools.env_check"], env=env, capture_output=True, text=True)


def test_no_torchvision_passes(tmp_path):
    assert _check(tmp_path).returncode == 0


def test_a_torchvision_that_imports_beside_torch_is_kept(tmp_path):
    done = _check(tmp_path, "import torch\n__version__ = '0.0'\n")
    assert done.returncode == 0 and done.stderr == ""


def test_a_mismatched_torchvision_is_refused_with_the_reason(tmp_path):
    done = _check(tmp_path, "raise RuntimeError('operator torchvision::nms does not exist')\n")
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "does not import beside torch" in lines[0] and "torchvision::nms" in lines[0], lines
