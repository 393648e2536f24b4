"""How ``dvc.yaml`` starts the stages that can run as several processes (the four trainings and ``rollout``):
section ``launch`` of ``params.yaml``, chosen as a hydra group (``conf/launch/<name>.yaml``; ``-S launch=cpu_2proc``).

``launch.command`` is derived when params are composed (an OmegaConf resolver registered here, like
``data.raw_root``) and templated in front of each such stage's script: ``python`` for one process, else
``accelerate launch --config_file <accelerate_config> --num_processes <processes> [machine flags]``. So a run on
N GPUs (or N CPU processes) is an ordinary ``dvc exp run``: the rendered command is what ``dvc.lock`` records, a
changed launcher reruns those stages, and the run cache keys on it. What each process does (its share of a global
batch, of the rollout's episodes) is the stages' own business (``kw.training.loop``, ``kw.rollout.rollout``).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass

from omegaconf import OmegaConf

from kw.config import check

ACCELERATE_CONFIGS = "conf/accelerate"  # accelerate / DeepSpeed set-ups, relative to the repository


def launch_command(
    processes: int,
    accelerate_config: str = "",
    machines: int = 1,
    machine_rank: int = 0,
    main_process_ip: str = "",
    main_process_port: int = 0,
) -> str:
    """The words ``dvc.yaml`` puts before a stage's script (see the module docstring); a bad combination raises
    :class:`ConfigError` naming the ``launch`` key."""
    check(int(processes) >= 1, "launch.processes", processes, "must be >= 1 (1: plain python)")
    check(
        int(machines) >= 1 and 0 <= int(machine_rank) < int(machines),
        "launch.machine_rank",
        machine_rank,
        f"must be in [0, launch.machines={machines})",
    )
    if int(processes) == 1 and int(machines) == 1 and not accelerate_config:
        return "python"
    check(
        bool(accelerate_config),
        "launch.accelerate_config",
        accelerate_config,
        f"more than one process needs an accelerate set-up (a file under {ACCELERATE_CONFIGS}/)",
    )
    check(
        accelerate_config.startswith(ACCELERATE_CONFIGS + "/")
        and accelerate_config.endswith(".yaml")
        and ".." not in accelerate_config,
        "launch.accelerate_config",
        accelerate_config,
        f"expected {ACCELERATE_CONFIGS}/<name>.yaml (relative to the repository)",
    )
    words = ["accelerate", "launch", "--config_file", accelerate_config, "--num_processes", str(int(processes))]
    if int(machines) > 1:  # accelerate's own multi-node flags; --num_processes counts every machine's processes
        check(bool(main_process_ip), "launch.main_process_ip", main_process_ip, "launch.machines > 1 needs it")
        words += [
            "--num_machines",
            str(int(machines)),
            "--machine_rank",
            str(int(machine_rank)),
            "--main_process_ip",
            main_process_ip,
        ]
    if int(main_process_port):
        words += ["--main_process_port", str(int(main_process_port))]
    return shlex.join(words)


if not OmegaConf.has_resolver("kw.launch_command"):
    OmegaConf.register_new_resolver("kw.launch_command", launch_command)


@dataclass
class LaunchConfig:
    """Section ``launch``: how many processes run the trainings and the rollout, under which accelerate set-up."""

    processes: int = 1  # in all, over every machine
    accelerate_config: str = ""  # conf/accelerate/<name>.yaml (DeepSpeed's ZeRO stage, mixed precision, backend)
    machines: int = 1  # multi-node: run `dvc exp run` on each machine with its own machine_rank
    machine_rank: int = 0
    main_process_ip: str = ""  # the rank-0 machine, when machines > 1
    main_process_port: int = 0  # 0: accelerate's default
    # Derived when params are composed (see the module docstring); never set by hand.
    command: str = (
        "${kw.launch_command:${.processes},${.accelerate_config},${.machines},${.machine_rank},"
        "${.main_process_ip},${.main_process_port}}"
    )

    def __post_init__(self) -> None:
        expected = launch_command(
            self.processes,
            self.accelerate_config,
            self.machines,
            self.machine_rank,
            self.main_process_ip,
            self.main_process_port,
        )
        if not self.command.startswith("${"):  # resolved: a hand-set value must not disagree
            check(
                self.command == expected,
                "launch.command",
                self.command,
                "is derived from the other launch keys: set those instead",
            )
