"""Pretrained weights named by params: where they may live, and loading them without pickle.

Params name weights by path (``train_gap.model.weights``, ``train_generator.model.pretrained``, ...).

- A **relative** path is resolved against the repository root (DVC runs stages there) and must stay inside one of
  :data:`PARAM_PATH_ROOTS`: ``..`` cannot climb out, so a params file someone sends cannot make a stage read files
  elsewhere on the machine. An **absolute** path is an explicit input the user typed and is taken as given.
- Weights are read from **safetensors only**: every ``from_pretrained`` gets ``use_safetensors=True``, and a folder
  that holds only pickle checkpoints (``*.bin``, ``*.pt``, ``*.ckpt``; ``torch.load`` of a pickle can run code) is
  refused with a message saying how to convert it. Nothing in ``kw`` calls ``pickle`` or ``torch.load``.
- A missing folder, config or weight file is an :class:`InputError` naming the param and its value, raised before
  any library call, so a stage fails in one line rather than in a traceback from inside diffusers.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path, PurePosixPath

from kw.errors import InputError

PARAM_PATH_ROOTS = ("weights", "data")  # where relative weight paths in params may point
PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".ckpt", ".pkl")


def check_param_path(key: str, value: str, kind: str = "") -> str:
    """Validate a path-valued param: '' (unset), absolute, or relative inside :data:`PARAM_PATH_ROOTS`; with
    ``kind`` ``folder`` or ``file``, a path that exists must be that (``/etc/passwd`` is no weights folder).

    A path that does not exist is left to the stage, so configs can be validated where the weights are absent.
    """
    if value and kind and os.path.exists(value) and os.path.isdir(value) != (kind == "folder"):
        what = "a weights folder (config.json and .safetensors)" if kind == "folder" else "a .safetensors file"
        raise InputError(f"{key}={value!r}: is a {'file' if kind == 'folder' else 'folder'}, not {what}")
    if not value or os.path.isabs(value):
        return value
    parts = PurePosixPath(os.path.normpath(value).replace(os.sep, "/")).parts
    if not parts or parts[0] == ".." or parts[0] not in PARAM_PATH_ROOTS:
        raise InputError(
            f"{key}={value!r}: a relative path must stay inside the repository's "
            f"{'/, '.join(PARAM_PATH_ROOTS)}/ folders (give an absolute path for weights elsewhere)"
        )
    return value


def _has_weights(folder: Path) -> tuple[bool, list[str]]:
    files = [p.name for p in folder.iterdir() if p.is_file()]
    return any(f.endswith(".safetensors") for f in files), [f for f in files if f.endswith(PICKLE_SUFFIXES)]


def pretrained_folder(key: str, root: str | Path, sub: str = "", need_config: bool = True) -> Path:
    """``root/sub`` checked to be a model folder with a config and safetensors weights, else an InputError."""
    folder = Path(root) / sub if sub else Path(root)
    where = f"{key}={str(root)!r}" + (f" ({sub}/)" if sub else "")
    if not folder.is_dir():
        raise InputError(f"{where}: folder {folder} not found (place the local weights there; nothing is downloaded)")
    if need_config and not (folder / "config.json").is_file():
        raise InputError(f"{where}: {folder} has no config.json (expected a diffusers/transformers model folder)")
    safe, pickled = _has_weights(folder)
    if not safe:
        if pickled:
            raise InputError(
                f"{where}: {folder} holds only pickle checkpoints ({', '.join(sorted(pickled)[:3])}); "
                "they are not loaded (unpickling can run code): convert them to safetensors "
                "(save_pretrained(..., safe_serialization=True))"
            )
        raise InputError(f"{where}: {folder} has no *.safetensors weights")
    return folder


def load_pretrained(cls, key: str, root: str | Path, sub: str = ""):
    """``cls.from_pretrained`` on a checked local folder, safetensors only, never from a hub."""
    folder = pretrained_folder(key, root, sub)
    return cls.from_pretrained(folder, local_files_only=True, use_safetensors=True)


def weights_file(key: str, path: str | Path) -> Path:
    """A single safetensors weight file named by a param, checked to exist."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{key}={str(path)!r}: file not found")
    if path.suffix != ".safetensors":
        raise InputError(f"{key}={str(path)!r}: only .safetensors files are loaded (no pickle)")
    return path


def check_finite(module, folder: str | Path) -> None:
    """An :class:`InputError` naming ``folder`` and the first tensor of ``module`` (parameters and buffers) that
    holds NaN or inf: such weights load without complaint and decode black frames or uniform gaps, so a damaged
    or diverged model is refused at load rather than scored."""
    import torch

    for name, tensor in [*module.named_parameters(), *module.named_buffers()]:
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise InputError(
                f"{folder}: tensor {name} holds NaN or inf (a damaged or diverged model): retrain it "
                "(dvc repro -f -s <its training stage>) or pull it again"
            )


@contextlib.contextmanager
def loading(folder: str | Path):
    """Turn what a damaged model folder raises while it loads (a truncated or empty safetensors file, garbage in
    config.json, a tensor of the wrong shape or a missing one) into one :class:`InputError` naming the folder."""
    from safetensors import SafetensorError

    try:
        yield
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, SafetensorError) as err:
        said = " ".join(str(err).split())
        raise InputError(
            f"{folder}: the model does not load (a damaged, half-pulled or mismatched folder?): "
            f"{type(err).__name__}: {said[:300]}"
        ) from None


def load_weights(folder: str | Path, model):
    """Load ``model.safetensors`` from a model folder (one the training stages write) into ``model`` (strict;
    safetensors: no pickle); returns ``model``."""
    from safetensors.torch import load_file

    model.load_state_dict(load_file(str(Path(folder) / "model.safetensors")))
    return model
