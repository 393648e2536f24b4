"""params.yaml is hydra's composition of conf/: plain `dvc repro` reads it as committed, so it must match."""

import re
import subprocess
import sys

import pytest
import yaml

from kw.tools.params import compose_params, validate
from conftest import REPO


def test_committed_params_equal_composed_default():
    committed = (REPO / "params.yaml").read_text(encoding="utf-8")
    assert committed == compose_params(config_dir=REPO / "conf"), "params.yaml is stale: run `make params`"


def test_user_interface_keys_exist():
    params = yaml.safe_load(compose_params(config_dir=REPO / "conf"))
    assert params["profile"] == "tiny"
    assert params["keyframe_ratio"] == 0.2
    assert params["keyframes"]["selection"] == "rdp"


def test_profiles_and_overrides_compose():
    smoke = yaml.safe_load(
        compose_params(["profile=smoke", "keyframe_ratio=0.1", "keyframes.selection=uniform"], REPO / "conf")
    )
    full = yaml.safe_load(compose_params(["profile=full"], REPO / "conf"))
    assert (smoke["profile"], smoke["keyframe_ratio"], smoke["keyframes"]["selection"]) == ("smoke", 0.1, "uniform")
    assert (smoke["prepare"]["height"], full["prepare"]["height"], full["prepare"]["width"]) == (32, 768, 1360)
    assert smoke["prepare"]["frames"] == full["prepare"]["frames"] == 81


def test_cli_check_detects_a_stale_file(tmp_path):
    stale = tmp_path / "params.yaml"
    stale.write_text(compose_params(config_dir=REPO / "conf").replace("keyframe_ratio: 0.2", "keyframe_ratio: 0.3"))
    kw = [sys.executable, "-m", "kw.tools.cli", "params", "--config-dir", str(REPO / "conf"), "--output", str(stale)]
    assert subprocess.run(kw + ["--check"], capture_output=True).returncode == 1
    assert subprocess.run(kw, capture_output=True).returncode == 0
    assert subprocess.run(kw + ["--check"], capture_output=True).returncode == 0


def test_the_data_source_switch_derives_what_dvc_yaml_reads(tmp_path):
    default = yaml.safe_load(compose_params(config_dir=REPO / "conf"))["data"]
    lerobot = default.pop("lerobot")
    assert default == {
        "source": "simulate",
        "libero_root": "",
        "lerobot_root": "",
        "raw_root": "data/raw",
        "simulate_stages": {"raw": "data/raw"},
    }
    assert lerobot["states"]["ee_pos"] == "observation.state[0:3]" and lerobot["action"] == "action"
    real = yaml.safe_load(compose_params(["data.source=libero", f"data.libero_root={tmp_path}"], REPO / "conf"))["data"]
    assert real["raw_root"] == str(tmp_path) and real["simulate_stages"] == {}  # no simulate stage
    other = yaml.safe_load(
        compose_params(
            [
                "data.source=lerobot",
                f"data.lerobot_root={tmp_path}",
                "+data.lerobot.states.joint_states=observation.joint_state",
            ],
            REPO / "conf",
        )
    )["data"]
    assert other["raw_root"] == str(tmp_path) and other["simulate_stages"] == {}
    assert other["lerobot"]["states"]["joint_states"] == "observation.joint_state"  # one entry added
    assert other["lerobot"]["states"]["ee_pos"] == "observation.state[0:3]"  # the defaults kept beside it


@pytest.mark.parametrize(
    "overrides, text",
    [
        (["data.source=libero"], "data.libero_root='': data.source=libero needs the absolute path"),
        (["data.source=libero", "data.libero_root=LIBERO/datasets"], "data.libero_root='LIBERO/datasets'"),
        (["data.source=hub"], "data.source='hub': expected one of ('simulate', 'libero', 'lerobot')"),
        (["data.source=lerobot"], "data.lerobot_root='': data.source=lerobot needs the absolute path"),
        (
            ["data.source=libero", "data.libero_root=/nowhere/LIBERO"],
            "data.libero_root='/nowhere/LIBERO': no such folder",
        ),
    ],
)
def test_a_bad_data_source_fails_at_composition(overrides, text):
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match=re.escape(text)):
        compose_params(overrides, REPO / "conf")


def test_derived_data_keys_cannot_be_set_by_hand():
    from kw.config import ConfigError

    text = compose_params(["data.raw_root=/elsewhere"], REPO / "conf")
    with pytest.raises(ConfigError, match="data.raw_root='/elsewhere': is derived from data.source"):
        validate(text)
