"""Helpers shared by the end-to-end tests."""

TRAINING = {"train_vae", "train_gap", "train_interp", "train_generator"}
DOWNSTREAM = {"rollout", "evaluate"}
ALL_STAGES = {"simulate", "prepare", "keyframes"} | TRAINING | DOWNSTREAM


def ran(proc) -> set:
    """The stages a ``dvc repro`` / ``dvc exp run`` ran, from its output."""
    return {line.split("'")[1] for line in (proc.stdout + proc.stderr).splitlines()
            if line.startswith("Running stage '")}
