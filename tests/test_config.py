import re

import pytest

from kw.config import ConfigError, load_section, structured
from kw.data.config import PrepareConfig
from kw.simulation.config import SimulateConfig
from kw.keyframes.config import KeyframesConfig, check_keyframe_ratio


def test_defaults_are_valid():
    assert PrepareConfig().frames == 81 and SimulateConfig().backend == "robosuite"


def test_unknown_key_is_named():
    with pytest.raises(ConfigError, match=r"prepare\.heigth"):
        structured(PrepareConfig, {"heigth": 64}, "prepare")


def test_wrong_type_is_named():
    with pytest.raises(ConfigError, match=r"prepare\.height"):
        structured(PrepareConfig, {"height": "tall"}, "prepare")


@pytest.mark.parametrize(
    "values, key",
    [
        ({"height": 60}, "prepare.height=60"),
        ({"width": 0}, "prepare.width=0"),
        ({"flip": "sideways"}, "prepare.flip='sideways'"),
        ({"min_steps": 40}, "prepare.min_steps=40"),
        ({"eval_suites": ["libero_90"]}, "prepare.eval_suites"),
        ({"on_bad_episode": "ignore"}, "prepare.on_bad_episode='ignore'"),
        ({"compression": 11}, "prepare.compression=11"),
        (
            {"train_suites": ["libero_90", "libero_90"]},
            "prepare.train_suites=['libero_90', 'libero_90']: names ['libero_90'] more than once",
        ),
        ({"eval_suites": ["libero_10", "libero_goal", "libero_10"]}, "prepare.eval_suites"),
        ({"read_timeout_s": 0}, "prepare.read_timeout_s=0"),
    ],
)
def test_out_of_range_prepare_values(values, key):
    with pytest.raises(ConfigError) as err:
        structured(PrepareConfig, values, "prepare", "params.yaml")
    assert key in str(err.value) and str(err.value).startswith("params.yaml: ")


@pytest.mark.parametrize("ratio", [0, 0.0, -0.1, 1.5, "0.2", True])
def test_keyframe_ratio_range(ratio):
    with pytest.raises(ConfigError, match="keyframe_ratio"):
        check_keyframe_ratio(ratio)


def test_keyframe_ratio_accepts_paper_values():
    assert [check_keyframe_ratio(r) for r in (0.1, 0.2, 0.4, 1.0, 1)] == [0.1, 0.2, 0.4, 1.0, 1.0]


def test_selection_values():
    assert KeyframesConfig("uniform").selection == "uniform"
    with pytest.raises(ConfigError, match="keyframes.selection='random'"):
        KeyframesConfig("random")


def test_load_section_errors(tmp_path):
    p = tmp_path / "params.yaml"
    with pytest.raises(ConfigError, match="not found"):
        load_section(PrepareConfig, "prepare", p)
    p.write_text("simulate: {}\n")
    with pytest.raises(ConfigError, match="section 'prepare' is missing"):
        load_section(PrepareConfig, "prepare", p)
    p.write_text("prepare: {height: 48, width: 32}\n")
    cfg = load_section(PrepareConfig, "prepare", p)
    assert (cfg.height, cfg.width, cfg.frames) == (48, 32, 81)


@pytest.mark.parametrize(
    "values, key", [({"dtype": "float8"}, "rollout.dtype='float8'"), ({"memory_gb": -1.0}, "rollout.memory_gb=-1.0")]
)
def test_out_of_range_rollout_values(values, key):
    from kw.rollout.config import RolloutConfig

    with pytest.raises(ConfigError, match=re.escape(key)):
        structured(RolloutConfig, values, "rollout")
