"""kw.tools.launch: the launcher dvc.yaml puts before the trainings' and the rollout's scripts, derived from params."""

from pathlib import Path

import pytest
import yaml

from kw.config import ConfigError
from kw.tools.launch import LaunchConfig, launch_command
from kw.tools.params import compose_params, validate

REPO = Path(__file__).resolve().parents[2]
SET_UPS = sorted(p.stem for p in (REPO / "conf" / "launch").glob("*.yaml"))


def test_the_command_for_one_process_many_and_many_machines():
    assert launch_command(1) == "python"
    assert (
        launch_command(2, "conf/accelerate/cpu_2proc.yaml")
        == "accelerate launch --config_file conf/accelerate/cpu_2proc.yaml --num_processes 2"
    )
    assert launch_command(16, "conf/accelerate/deepspeed_zero2.yaml", 2, 1, "10.0.0.1", 29500) == (
        "accelerate launch --config_file conf/accelerate/deepspeed_zero2.yaml --num_processes 16 --num_machines 2 "
        "--machine_rank 1 --main_process_ip 10.0.0.1 --main_process_port 29500"
    )


@pytest.mark.parametrize(
    "args, key",
    [
        ((0,), "launch.processes"),
        ((2,), "launch.accelerate_config"),
        ((2, "my.yaml"), "launch.accelerate_config"),
        ((2, "conf/accelerate/../../x.yaml"), "launch.accelerate_config"),
        ((4, "conf/accelerate/a.yaml", 2, 2), "launch.machine_rank"),
        ((4, "conf/accelerate/a.yaml", 2, 0), "main_process_ip"),
    ],
)
def test_impossible_set_ups_are_one_line(args, key):
    with pytest.raises(ConfigError, match=key):
        launch_command(*args)


def test_a_hand_set_command_is_refused():
    with pytest.raises(ConfigError, match="launch.command='torchrun'.*derived"):
        LaunchConfig(command="torchrun")


@pytest.mark.parametrize("name", SET_UPS)
def test_every_set_up_composes_and_names_a_file_that_exists(name):
    params = validate(compose_params(["profile=full", f"launch={name}"], REPO / "conf"))
    if params.launch.accelerate_config:
        accelerate = yaml.safe_load((REPO / params.launch.accelerate_config).read_text())
        assert accelerate["num_processes"] == params.launch.processes, name


def test_the_profiles_name_their_set_ups():
    tiny, full, dry = (validate(compose_params([f"profile={p}"], REPO / "conf")) for p in ("tiny", "full", "full_dry"))
    assert tiny.launch.command == dry.launch.command == "python"
    assert full.launch.processes == 8 and full.launch.accelerate_config.endswith("deepspeed_zero2.yaml")
    assert full.train_generator.model.lora_rank == 0
    lora = validate(compose_params(["profile=full", "launch=lora_1gpu"], REPO / "conf"))
    assert lora.launch.command == "python" and lora.train_generator.model.lora_rank == 64


def test_dvc_yaml_starts_the_parallel_stages_through_the_launcher():
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    launched = {name for name, stage in stages.items() if stage.get("cmd", "").startswith("${launch.command} ")}
    assert launched == {"train_gap", "train_interp", "train_vae", "train_generator", "rollout"}


def test_the_gpu_check_starts_through_the_dags_set_ups():
    """benchmarks/gpu_check.sh takes its launchers from the same conf/launch names a `dvc exp run` uses."""
    import re

    script = (REPO / "benchmarks" / "gpu_check.sh").read_text()
    named = set(re.findall(r"launch=(\w+)", script))
    assert named == {"zero2_8gpu", "lora_1gpu"} and named <= set(SET_UPS)
    assert "accelerate.commands.launch" not in script and "--config_file" not in script
