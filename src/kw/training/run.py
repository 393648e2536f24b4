"""What every training stage does around ``kw.training.loop.fit``: fingerprint, checkpoints, the model folder, the plot.

A model folder holds ``model.safetensors`` (weights), ``config.json`` (the model config, enough to rebuild the
module) and ``meta.json`` (data digests, steps, final loss), plus ``loss.png``: all functions of the inputs, so an
interrupted-and-resumed run writes the same bytes as an uninterrupted one. No code digest goes into the folder: an
edit that changes no weight (a comment, a moved function) leaves the folder's bytes, and so its DVC hash, as they
are. How the run went (``fingerprint``, ``resumed_from``, ``seconds``) is recorded in ``<checkpoint_dir>/run.json``.
Every step's loss and learning rate go to the stage's DVCLive folder as the run goes (``dvc.yaml`` declares its
``metrics.json`` a metric and its ``plots/metrics`` curves a plot; see :func:`kw.training.loop.fit`). The folder
is written under a temporary name and renamed, so a killed stage leaves the previous model intact; checkpoints live
in their own (persistent) folder and are resumed only when the fingerprint matches: model config, loop config, data
and pretrained-weights digests, and the stage's code (its script and the ``kw`` sources it imports, the same files
as its DVC code deps). A killed run resumes, a longer one continues, a changed one starts over (its old checkpoints
moved aside, see :mod:`kw.training.loop`).
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Callable, Dict, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

from kw.config import as_dict, weight_paths  # noqa: E402
from kw.io import atomic_path, file_digest, write_json  # noqa: E402
from kw.training.sources import script_code_digest  # noqa: E402
from kw.training.weight_digests import WeightDigests  # noqa: E402
from kw.training.config import LoopConfig  # noqa: E402
from kw.training.loop import TrainResult, fit, write_empty_live  # noqa: E402

RUN_RECORD = "run.json"  # in the checkpoint folder: fingerprint, steps, resumed_from, seconds of the last run

log = logging.getLogger(__name__)


def code_digest() -> str:
    """Digest of the code this process trains with: the running script and the ``kw`` sources it imports (for a
    stage, its DVC code deps, :func:`kw.training.sources.script_code_digest`). A checkpoint made by other code is not
    resumed, and an edit elsewhere in ``kw`` (a metric, the report) does not discard an interrupted run."""
    import sys

    import kw

    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    return script_code_digest(script, Path(kw.__file__).resolve().parent.parent)


# Loop settings that do not change what step s computes: how long to train, how often to log and checkpoint, and
# how many processes build the batches. How long to train does change it when the learning rate decays at the end.
RESUMABLE_ACROSS = ("steps", "epochs", "log_every", "checkpoint_every", "keep_checkpoints", "workers", "prefetch")


def fingerprint(model_config, loop: LoopConfig, data: Dict[str, str]) -> str:
    """What a checkpoint must match to be resumed: model and loop config (less ``RESUMABLE_ACROSS``, so that
    raising ``loop.steps`` continues a run with a constant lr; a decaying lr keeps the resolved ``steps`` in),
    data digests, code."""
    resumable = RESUMABLE_ACROSS if not loop.lr_decay_steps else tuple(k for k in RESUMABLE_ACROSS if k != "steps")
    trajectory = {k: v for k, v in as_dict(loop).items() if k not in resumable}
    blob = json.dumps(
        {"model": as_dict(model_config), "loop": trajectory, "data": data, "code": code_digest()}, sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def save_model(folder: Path, model: torch.nn.Module, model_config, meta: dict) -> None:
    """Weights (contiguous CPU tensors), config and meta into an existing ``folder``."""
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(folder / "model.safetensors"))
    write_json(folder / "config.json", as_dict(model_config))
    write_json(folder / "meta.json", meta)


def plot_losses(path: Path, losses, title: str) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot([r["step"] for r in losses], [r["loss"] for r in losses], lw=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


def train_and_save(
    name: str,
    model: torch.nn.Module,
    loss_fn: Callable,
    dataset,
    model_config,
    loop: LoopConfig,
    data_paths: Sequence[str | Path],
    out_dir: str | Path,
    checkpoint_dir: str | Path,
    live_dir: str | Path,
    parameters=None,
    extra_meta: dict | None = None,
    save: Callable[[Path, torch.nn.Module], None] | None = None,
    ema_decay: float = 0.0,
) -> TrainResult:
    """Fit (live metrics into ``live_dir``), then write the model folder. ``data_paths`` are hashed into the
        fingerprint. ``save(folder, model)`` writes the weights (default: ``model.safetensors``; diffusers models pass
        their own ``save_pretrained``); config.json, meta.json and loss.png are always written. ``ema_decay`` > 0 writes
    the moving average of the weights (``kw.training.loop.fit``)."""
    from accelerate import PartialState

    data = {str(p): file_digest(p) for p in data_paths}
    # pretrained weights the model starts from: replaced in place, they must not resume the old run's checkpoints
    # (their digests are recorded beside the checkpoints, so tens of GB are not read again at every start)
    digests = WeightDigests(checkpoint_dir)
    data.update({f"weights:{p}": digests[p] for p in weight_paths(model_config)})
    if PartialState().is_main_process:
        digests.save()
    loop = loop.steps_for(len(dataset))  # epochs -> steps for this dataset
    fp = fingerprint(model_config, loop, data)
    per = f" ({loop.epochs:g} epochs)" if loop.epochs else ""
    log.info(
        "%s: %d samples, %d steps%s, batch %d, fingerprint %s, CPU kernels %s (KW_CPU_ISA: see kw)",
        name,
        len(dataset),
        loop.steps,
        per,
        loop.batch_size,
        fp,
        torch.backends.cpu.get_cpu_capability(),
    )
    result = fit(
        model,
        loss_fn,
        dataset,
        loop,
        checkpoint_dir,
        fp,
        desc=name,
        parameters=parameters,
        live_dir=live_dir,
        ema_decay=ema_decay,
    )
    # meta.json is a function of the inputs (a resumed run writes the same bytes as an uninterrupted one); how this
    # run went (resumed from which step, how long) is run bookkeeping, kept beside the checkpoints.
    meta = {
        "stage": name,
        "data": data,
        "samples": len(dataset),
        "steps": result.steps,
        "epochs": round(result.steps * loop.batch_size / max(len(dataset), 1), 4),
        "final_loss": result.losses[-1]["loss"] if result.losses else None,
        "parameters": sum(p.numel() for p in model.parameters()),
        **(extra_meta or {}),
    }
    if not PartialState().is_main_process:  # one writer: the weights are the same on every process
        return result
    write_json(
        Path(checkpoint_dir) / RUN_RECORD,
        {
            "fingerprint": fp,
            "steps": result.steps,
            "resumed_from": result.resumed_from,
            "seconds": round(result.seconds, 1),
        },
    )
    with atomic_path(out_dir, is_dir=True) as tmp:
        unwrapped = getattr(model, "module", model)
        if save is None:
            save_model(tmp, unwrapped, model_config, meta)
        else:
            save(tmp, unwrapped)
            write_json(tmp / "config.json", as_dict(model_config))
            write_json(tmp / "meta.json", meta)
        plot_losses(tmp / "loss.png", result.losses, f"{name}: {meta['parameters']:,} parameters")
    return result


def save_untrained(
    name: str, model: torch.nn.Module, model_config, out_dir: str | Path, live_dir: str | Path, reason: str
) -> None:
    """A model folder for a model the run does not use (e.g. FILM at ``keyframe_ratio=1.0``, where every frame
    is a key frame): initial weights, ``steps`` 0 and the reason in meta.json, an empty DVCLive folder."""
    meta = {
        "stage": name,
        "steps": 0,
        "final_loss": None,
        "unused": reason,
        "parameters": sum(p.numel() for p in model.parameters()),
    }
    with atomic_path(out_dir, is_dir=True) as tmp:
        save_model(tmp, model, model_config, meta)
    write_empty_live(live_dir)
    log.warning("%s: not trained: %s", name, reason)
