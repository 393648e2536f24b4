"""One training loop for every learned part (generator, gap estimator, interpolator), built on ``accelerate``.

What it guarantees:
- **Deterministic data order and noise**: step ``s`` (1-based, counted in optimizer updates) draws its global
  batch from a per-epoch permutation seeded by ``(seed, epoch)``, split across processes by rank; each sample is
  built under its own seed and torch's RNG is seeded with ``(seed, s, rank, k)`` before the loss of micro-batch
  ``k`` (``kw.training.batches``). A run resumed from a checkpoint therefore sees exactly the batches and noise an
  uninterrupted run would have seen, whatever ``loop.workers``.
- **Input pipeline**: a ``DataLoader`` with ``loop.workers`` worker processes, ``loop.prefetch`` micro-batches
  ahead per worker and pinned memory on CUDA, whose batch sampler is the step schedule.
- **Resume**: every ``checkpoint_every`` steps, ``accelerator.save_state`` (model, optimizer, scaler) plus the loss
  of every step so far go to ``<checkpoint_dir>/step_<s>`` (written under a temporary name, then renamed); a rerun
  loads the newest complete one whose ``fingerprint`` (config + data hash, given by the caller) matches and whose
  step is at most ``steps``, and skips the steps it holds. Raising ``steps`` continues a finished run.
- **Nothing is deleted that the user did not ask for**: checkpoints of another fingerprint (other config, data or
  code) are moved aside to ``<checkpoint_dir>/stale-<their fingerprint>/``, not removed; only the
  ``keep_checkpoints`` rule prunes a run's own older checkpoints.
- **Scale**: mixed precision, gradient accumulation and multi-process/multi-node come from ``accelerate launch``
  and the config; DeepSpeed is used when the launcher's config asks for it (see ``conf/accelerate/``), with its
  micro-batch, accumulation, batch and clipping filled from the loop config (:func:`configure_deepspeed`).
- **Live metrics**: with ``live_dir``, every step's loss and learning rate go to a DVCLive folder through
  accelerate's DVCLive tracker as the run goes (``<live_dir>/metrics.json``: the latest values, which ``dvc exp
  show`` reads; ``<live_dir>/plots/metrics/{loss,lr}.tsv``: the curves ``dvc plots show`` draws). A resumed run
  first replays the steps its checkpoint holds, so the folder ends byte-identical to an uninterrupted run's.
- **Learning rate**: set before every update from :meth:`LoopConfig.lr_at` (constant, or a cosine tail), a function
  of the step alone, so resuming restores it without scheduler state.
- **EMA** (``ema_decay`` > 0): an exponential moving average of the trained parameters (diffusers' ``EMAModel``,
  warmed up as ``(1 + s) / (10 + s)``), updated once per optimizer step, saved beside each checkpoint as
  ``ema.safetensors`` (resumed exactly, no pickle) and copied into the model at the end: the model written is the
  average, as diffusion training usually ships it.
- tqdm progress on the main process.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np
import torch
from tqdm import tqdm

from kw.errors import InputError, no_room
from kw.faults import fault_point
from kw.training.batches import StepBatchSampler, make_loader, micro_batch_size, step_seed
from kw.training.config import LoopConfig

log = logging.getLogger(__name__)


@dataclass
class TrainResult:
    steps: int
    resumed_from: int  # 0 when started from scratch
    losses: List[Dict[str, float]]  # [{"step": s, "loss": l}, ...] every log_every steps and the last
    seconds: float  # wall time of this invocation (excludes earlier, interrupted ones)


def seed_everything(seed: int) -> None:
    """Seed torch (CPU and CUDA) and numpy's legacy global RNG: call before building a model, so that its random
    initialisation is part of "same params and seed, same artifacts"."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)


def _checkpoints(folder: Path) -> List[Path]:
    done = [p for p in folder.glob("step_*") if p.is_dir() and (p / "loop.json").is_file()]
    return sorted(done, key=lambda p: int(p.name.split("_")[1]))


def state_files(checkpoint: Path) -> Dict[str, int]:
    """``{path under the checkpoint: size in bytes}`` of its saved state, recorded in ``loop.json`` so that a file
    cut short later (a full disk, a copy that stopped) is found before it is loaded (sizes: hashing a 5B model's
    optimizer state at every checkpoint would cost minutes)."""
    return {
        p.relative_to(checkpoint).as_posix(): p.stat().st_size
        for p in sorted(checkpoint.rglob("*"))
        if p.is_file() and p.name != "loop.json"
    }


def _loop_record(ckpt: Path) -> Optional[dict]:
    try:
        meta = json.loads((ckpt / "loop.json").read_text())
        if isinstance(meta, dict) and isinstance(meta.get("step"), int):
            return meta
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        pass
    log.warning("%s: loop.json is unreadable; that checkpoint is not resumed (left where it is)", ckpt)
    return None


def checkpoint_problem(ckpt: Path, meta: dict) -> Optional[str]:
    """Why checkpoint ``ckpt`` cannot be resumed as recorded in its ``meta`` (``loop.json``), or None. Checkpoints
    written before sizes were recorded are taken as they are."""
    recorded = meta.get("files")
    if recorded is None:
        return None
    found = state_files(ckpt)
    for name, size in recorded.items():
        if name not in found:
            return f"{name} is missing"
        if found[name] != size:
            return f"{name} has {found[name]} bytes, {size} were saved"
    return None


def _move_aside(folder: Path, fingerprint: str) -> None:
    """Checkpoints of another fingerprint -> ``stale-<theirs>/`` beside them (and incomplete ``.step_*.tmp``
    writes, which are no checkpoint, removed), so that a changed config never destroys a long run."""
    for tmp in folder.glob(".step_*.tmp"):
        shutil.rmtree(tmp)
    moved: Dict[str, int] = {}
    for ckpt in _checkpoints(folder):
        meta = _loop_record(ckpt)
        theirs = str(meta.get("fingerprint", "unknown")) if meta else "unreadable"
        if theirs == fingerprint:
            continue
        dest = folder / f"stale-{theirs}"
        dest.mkdir(exist_ok=True)
        if (dest / ckpt.name).exists():  # the same checkpoint moved before and made again: keep the first
            dest = dest / f"again-{time.strftime('%Y%m%d-%H%M%S')}"
            dest.mkdir()
        ckpt.rename(dest / ckpt.name)
        moved[str(dest)] = moved.get(str(dest), 0) + 1
    for dest, n in moved.items():
        log.warning(
            "moved %d checkpoint(s) of another config, data or code to %s (delete it when no longer needed)", n, dest
        )


def _logged(history: List[Dict[str, float]], cfg: LoopConfig, last: int) -> List[Dict[str, float]]:
    """The loss log: every ``log_every``-th step and the last one of ``history`` (one row per step)."""
    return [r for r in history if r["step"] % cfg.log_every == 0 or r["step"] in (cfg.steps, last)]


LIVE_METRICS = ("loss", "lr")  # what the DVCLive folder records per step


def live_kwargs(live_dir: str | Path) -> dict:
    """``dvclive.Live`` arguments for a stage's folder: DVC runs the stage, so DVCLive neither saves an experiment
    nor writes a ``dvc.yaml`` of its own (``dvc.yaml`` declares the folder's metrics and plots)."""
    return {"dir": str(live_dir), "save_dvc_exp": False, "dvcyaml": None}


def write_empty_live(live_dir: str | Path) -> None:
    """The DVCLive folder of a stage that trains nothing (a pretrained or unused model): ``metrics.json`` without
    values and header-only curves, so that the outputs ``dvc.yaml`` declares exist."""
    from dvclive import Live

    Live(**live_kwargs(live_dir)).end()
    plots = Path(live_dir) / "plots" / "metrics"
    plots.mkdir(parents=True, exist_ok=True)
    for name in LIVE_METRICS:
        (plots / f"{name}.tsv").write_text(f"step\t{name}\n")


def configure_deepspeed(accelerator, cfg: LoopConfig, micro: int) -> None:
    """Fill the launcher's DeepSpeed config from the loop config, so no ``auto`` is left that needs a DataLoader
    handed to ``accelerator.prepare`` (the loop shards its own batches). A value the launcher's file set
    differently is overridden, with a warning: the loop config is the one source of these numbers."""
    plugin = getattr(accelerator.state, "deepspeed_plugin", None)
    if plugin is None:
        return
    wanted = {
        "train_micro_batch_size_per_gpu": micro,
        "gradient_accumulation_steps": cfg.grad_accum,
        "train_batch_size": cfg.batch_size,
        "gradient_clipping": cfg.max_grad_norm,
    }
    for key, value in wanted.items():
        given = plugin.deepspeed_config.get(key, "auto")
        if given not in ("auto", value):
            log.warning("DeepSpeed %s=%s in the launcher's config; using the loop config's %s", key, given, value)
        plugin.deepspeed_config[key] = value
    accelerator.gradient_accumulation_steps = cfg.grad_accum
    log.info("DeepSpeed ZeRO-%s: %s", plugin.zero_stage, {k: plugin.deepspeed_config[k] for k in wanted})


def _resume(accelerator, checkpoint_dir: Path, fingerprint: str, steps: int, ema, desc: str):
    """``(start_step, history)`` of the newest complete checkpoint of this ``fingerprint`` within ``steps``, its
    state loaded into the accelerator's objects (and ``ema``); ``(0, [])`` when there is none. A damaged one is
    passed over, with a warning, for the one before it."""
    for ckpt in reversed(_checkpoints(checkpoint_dir)):
        meta = _loop_record(ckpt)
        if meta is None or meta.get("fingerprint") != fingerprint or meta["step"] > steps:
            continue  # later ones wait for more steps
        problem = checkpoint_problem(ckpt, meta)
        if problem:
            log.warning(
                "%s: %s is damaged (%s); trying the checkpoint before it (the damaged one is left where it is)",
                desc,
                ckpt,
                problem,
            )
            continue
        accelerator.load_state(str(ckpt / "state"))
        if ema is not None:
            load_ema(ema, ckpt / EMA_FILE, meta["step"])
        log.info("%s: resuming from %s (step %d of %d)", desc, ckpt, meta["step"], steps)
        return meta["step"], meta["losses"]
    return 0, []


def _update(accelerator, model, optimizer, params, loss_fn: Callable, batches, cfg: LoopConfig, step: int) -> float:
    """Optimizer step ``step``: ``cfg.grad_accum`` micro-batches, each seeded by (seed, step, process, micro-batch)
    so a resumed run draws what an uninterrupted one does; returns the step's loss averaged over processes."""
    total = 0.0
    for group in optimizer.param_groups:
        group["lr"] = cfg.lr_at(step)
    for k in range(cfg.grad_accum):
        batch = next(batches)
        torch.manual_seed(step_seed(cfg.seed, step, accelerator.process_index, k))
        batch = {key: v.to(accelerator.device, non_blocking=True) for key, v in batch.items()}
        with accelerator.accumulate(model):
            with accelerator.autocast():
                loss = loss_fn(model, batch)
            accelerator.backward(loss)
            if accelerator.sync_gradients and cfg.max_grad_norm > 0:
                accelerator.clip_grad_norm_(params, cfg.max_grad_norm)
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        total += float(accelerator.gather(loss.detach()[None]).mean()) / cfg.grad_accum
    return total


def fit(
    model: torch.nn.Module,
    loss_fn: Callable[[torch.nn.Module, Dict[str, torch.Tensor]], torch.Tensor],
    dataset,
    cfg: LoopConfig,
    checkpoint_dir: str | Path,
    fingerprint: str,
    desc: str = "train",
    parameters: Optional[Sequence[torch.nn.Parameter]] = None,
    stop_after: Optional[int] = None,
    live_dir: Optional[str | Path] = None,
    ema_decay: float = 0.0,
) -> TrainResult:
    """Train ``model`` for ``cfg.steps`` updates of ``loss_fn(model, batch)`` on ``dataset`` (a sequence of dicts
    of arrays); returns the loss log. ``parameters`` (default: all trainable ones) are optimised.
    ``stop_after`` ends early after that step (tests use it to simulate an interrupted run); ``live_dir``: the
    DVCLive folder of per-step metrics (none without it); ``ema_decay`` > 0: the model ends as the moving average of
    its parameters (see the module docstring)."""
    from accelerate import Accelerator

    # 1. the accelerator (processes, precision, DeepSpeed), the optimizer and the moving average
    accelerator = Accelerator(
        mixed_precision=cfg.mixed_precision,
        gradient_accumulation_steps=cfg.grad_accum,
        log_with="dvclive" if live_dir is not None else None,
    )
    micro = micro_batch_size(cfg.batch_size, cfg.grad_accum, accelerator.num_processes)
    configure_deepspeed(accelerator, cfg, micro)
    if accelerator.num_processes > 1 or accelerator.distributed_type.value != "NO":
        # each process's share of a batch and its sample seeds depend on the process count, and a DeepSpeed
        # checkpoint is not a plain one: a checkpoint of another set-up is moved aside, not resumed
        fingerprint = f"{fingerprint}-{accelerator.num_processes}x{accelerator.distributed_type.value.lower()}"
    params = list(parameters) if parameters is not None else [p for p in model.parameters() if p.requires_grad]
    opt_cls = torch.optim.AdamW if cfg.optimizer == "adamw" else torch.optim.Adam
    optimizer = opt_cls(params, lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    model, optimizer = accelerator.prepare(model, optimizer)
    ema = None
    if ema_decay:
        from diffusers.training_utils import EMAModel

        ema = EMAModel(params, decay=ema_decay)

    # 2. resume: checkpoints of another fingerprint moved aside, the newest matching one loaded
    checkpoint_dir = Path(checkpoint_dir)
    if checkpoint_dir.exists() and accelerator.is_main_process:  # (other files there, e.g. a latent cache, stay)
        _move_aside(checkpoint_dir, fingerprint)
    accelerator.wait_for_everyone()
    start_step, history = _resume(accelerator, checkpoint_dir, fingerprint, cfg.steps, ema, desc)

    # 3. train: one seeded update a step, the loss logged live, a checkpoint every checkpoint_every steps
    if live_dir is not None:
        accelerator.init_trackers(desc, init_kwargs={"dvclive": live_kwargs(live_dir)})
        for row in history:  # the checkpoint's steps first: the same files as a run never interrupted
            accelerator.log({"loss": row["loss"], "lr": row.get("lr", cfg.lr)}, step=row["step"])
    began = time.perf_counter()
    last = min(cfg.steps, stop_after or cfg.steps)
    model.train()
    bar = tqdm(
        range(start_step + 1, last + 1),
        desc=desc,
        unit="step",
        mininterval=5,
        disable=not accelerator.is_local_main_process,
    )
    sampler = StepBatchSampler(
        len(dataset),
        cfg.batch_size,
        cfg.grad_accum,
        cfg.seed,
        accelerator.num_processes,
        accelerator.process_index,
        start_step + 1,
        last,
    )
    batches = iter(
        make_loader(dataset, sampler, cfg.workers, cfg.prefetch, pin_memory=accelerator.device.type == "cuda")
    )
    for step in bar:
        total = _update(accelerator, model, optimizer, params, loss_fn, batches, cfg, step)
        if ema is not None:
            ema.step(params)
        if not math.isfinite(total):
            raise InputError(
                f"{desc}: the loss is {total} at step {step}: training diverged (lower loop.lr, or clip "
                "with loop.max_grad_norm); the checkpoints before it are kept"
            )
        lr = float(optimizer.param_groups[0]["lr"])
        history.append({"step": step, "loss": total, "lr": lr})
        if live_dir is not None:
            accelerator.log({"loss": total, "lr": lr}, step=step)
        if step % cfg.log_every == 0 or step == cfg.steps:
            bar.set_postfix(loss=f"{total:.4g}")
        if (cfg.checkpoint_every and step % cfg.checkpoint_every == 0) or step == cfg.steps:
            _save_checkpoint(accelerator, checkpoint_dir, step, history, fingerprint, cfg.keep_checkpoints, desc, ema)
    bar.close()
    # 4. the model ends as the moving average, when there is one
    if ema is not None:
        ema.copy_to(params)
    if live_dir is not None:
        accelerator.end_training()
    accelerator.wait_for_everyone()
    return TrainResult(
        steps=last, resumed_from=start_step, losses=_logged(history, cfg, last), seconds=time.perf_counter() - began
    )


EMA_FILE = "ema.safetensors"


def load_ema(ema, path: Path, step: int) -> None:
    """Put the moving average saved at ``path`` (tensors ``"0"``, ``"1"``, ... in parameter order) back into
    ``ema``, ``step`` optimizer steps in."""
    from safetensors.torch import load_file

    saved = load_file(str(path))
    if len(saved) != len(ema.shadow_params):
        raise ValueError(f"{path}: {len(saved)} averaged tensors, the model has {len(ema.shadow_params)}")
    ema.shadow_params = [saved[str(i)].to(p.device, p.dtype) for i, p in enumerate(ema.shadow_params)]
    ema.optimization_step = step


def _save_checkpoint(
    accelerator, folder: Path, step: int, losses, fingerprint: str, keep: int, name: str = "train", ema=None
) -> None:
    """``step_<s>/state`` + ``loop.json``, complete or absent (temporary name, then rename)."""
    final = folder / f"step_{step}"
    tmp = folder / f".step_{step}.tmp"
    if accelerator.is_main_process:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    accelerator.wait_for_everyone()
    try:
        accelerator.save_state(str(tmp / "state"))
        accelerator.wait_for_everyone()  # every rank's files are written before their sizes are recorded
        if accelerator.is_main_process:
            if ema is not None:
                from safetensors.torch import save_file

                save_file(
                    {str(i): t.detach().contiguous().cpu() for i, t in enumerate(ema.shadow_params)},
                    str(tmp / EMA_FILE),
                )
            (tmp / "loop.json").write_text(
                json.dumps({"step": step, "losses": losses, "fingerprint": fingerprint, "files": state_files(tmp)})
            )
    except (OSError, RuntimeError) as err:
        code = no_room(err)
        if code is None:
            raise
        shutil.rmtree(tmp, ignore_errors=True)  # the half-written checkpoint; the earlier ones are kept
        raise OSError(code, os.strerror(code), str(final)) from None
    if accelerator.is_main_process:
        fault_point(f"{name}.checkpoint_rename")
        shutil.rmtree(final, ignore_errors=True)
        tmp.rename(final)
        for old in _checkpoints(folder)[:-keep] if keep > 0 else []:
            shutil.rmtree(old)
    accelerator.wait_for_everyone()
    fault_point(f"{name}.checkpoint")
