"""``kw predict``: the trained world model on one image and one instruction, outside the DAG.

One image (any size) + one instruction -> K key frames (the generator) -> gaps (the gap estimator) -> the F-frame
video (FILM), through the pipeline object the ``rollout`` stage uses (:class:`kw.rollout.pipeline.KeyWorld`). Written to
``out``:

- ``video.mp4``: the F frames, H.264 (yuv420p) at the prepared frame rate, enlarged 2x;
- ``keyframes.png``: the generated key frames in a row, each labelled with its frame number (0..F-1);
- ``prediction.json``: instruction, image, sizes, K, F, the gaps and key-frame positions, the seconds per component.

Image handling: the image is read as RGB (any format OpenCV reads; PNG/JPEG). It is centre-cropped to the model's
aspect ratio (the largest centred window of height : width = the model's), then resized to the model's size with
area interpolation (downscaling) or bicubic (upscaling), so nothing is stretched. Conventions: images upright
``(H, W, 3) uint8``; frame 0 of the video is the (cropped, resized) input itself, as in the rollout stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from kw.errors import InputError


OUTPUTS = ("video.mp4", "keyframes.png", "prediction.json")  # what run_predict writes into its folder
MAX_FRAMES = 2049  # 128 s at 16 Hz; more is a typo, and the video would not fit in memory at the full size
MAX_SEED = 2**63 - 1  # torch.manual_seed's range


@dataclass
class Prediction:
    video: np.ndarray  # (F, H, W, 3) uint8; the key frames are video[positions]
    positions: np.ndarray  # (K,) int64, frame index of each key frame
    seconds: Dict[str, float]  # generate / gap / interpolate / total


def fit_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(h, w, 3) uint8`` -> ``(height, width, 3) uint8``: centre crop to the target aspect, then resize."""
    import cv2

    h, w = image.shape[:2]
    if h * width > w * height:  # too tall: crop rows
        crop = int(round(w * height / width))
        top = (h - crop) // 2
        image = image[top : top + crop]
    else:  # too wide: crop columns
        crop = int(round(h * width / height))
        left = (w - crop) // 2
        image = image[:, left : left + crop]
    shrink = image.shape[0] > height
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC)


def read_image(path: str | Path) -> np.ndarray:
    """RGB ``(H, W, 3) uint8`` from an image file; one-line errors for a missing or unreadable file."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image not found")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{path}: not an image OpenCV can read (PNG, JPEG, ...)")
    return bgr[:, :, ::-1].copy()


def model_dirs(models: str | Path) -> Dict[str, Path]:
    """``models/{vae,generator,gap,interp}``, each checked to hold a trained model's config.json."""
    root = Path(models)
    dirs = {name: root / name for name in ("vae", "generator", "gap", "interp")}
    missing = [str(d) for d in dirs.values() if not (d / "config.json").is_file()]
    if missing:
        raise InputError(
            f"{root}: no trained models ({', '.join(missing)} missing); run `dvc repro` (or `make run`) "
            "first, or pass --models DIR"
        )
    return dirs


def predict(models, image: np.ndarray, instruction: str, k: int, frames: int, cfg, seed: int = 0) -> Prediction:
    """``image (H, W, 3) uint8`` at the models' size + ``instruction`` -> :class:`Prediction` of ``frames`` frames
    with ``k`` key frames: what the rollout stage runs for each episode (``KeyWorld.imagine``). ``models``:
    a :class:`kw.rollout.pipeline.KeyWorld`; ``cfg``: a ``RolloutConfig`` (sampling steps, guidance, chunk)."""
    from kw.visual.tensors import to_model, to_uint8

    answer = models.imagine(to_model(image[None]), [instruction], [seed], k, frames, cfg)
    positions = np.concatenate([[0], np.cumsum(answer.gaps[0])]).astype(np.int64)
    return Prediction(video=to_uint8(answer.video)[0], positions=positions, seconds=answer.seconds)


def run_predict(
    image_path: str | Path,
    instruction: str,
    models_dir: str | Path,
    out_dir: str | Path,
    ratio: Optional[float] = None,
    frames: int = 81,
    cfg=None,
    seed: int = 0,
    provenance: Optional[Dict[str, object]] = None,
) -> Dict[str, object]:
    """``kw predict``: read, fit, predict, write ``video.mp4``, ``keyframes.png`` and ``prediction.json`` into
    ``out_dir``, staged together and moved into place only once all three are complete (a failure leaves the
    previous call's three as they were; other files there are left alone). ``ratio`` None: the key-frame count the
    generator was trained with; ``provenance``: fields added to the record (the DVC experiment the models came from).
    Returns the JSON record."""
    import cv2
    import torch

    from kw.data.config import PrepareConfig
    from kw.io import atomic_files, check_writable, read_json, write_json
    from kw.keyframes.rdp import keyframe_count
    from kw.visual.sheets import contact_sheet
    from kw.visual.video import labelled_panels, write_h264
    from kw.rollout.config import RolloutConfig
    from kw.rollout.pipeline import KeyWorld

    try:
        instruction.encode("utf-8")
    except UnicodeEncodeError:  # bytes the shell passed that are not UTF-8 arrive as lone surrogates
        raise InputError(
            f"--instruction={instruction.encode('utf-8', 'backslashreplace').decode()}: not valid UTF-8 text"
        ) from None
    if not instruction.strip():
        raise InputError("--instruction is empty: say what the robot should do")
    if not 2 <= frames <= MAX_FRAMES:
        raise InputError(f"--frames={frames}: must be in [2, {MAX_FRAMES}]")
    if not 0 <= seed <= MAX_SEED:
        raise InputError(f"--seed={seed}: must be in [0, 2**63 - 1]")
    out = Path(out_dir)  # every argument is checked before the models load (tens of seconds at full size)
    check_writable(out, is_dir=True)
    for name in OUTPUTS:
        check_writable(out / name)
    image = read_image(image_path)
    dirs = model_dirs(models_dir)
    meta = read_json(dirs["generator"] / "meta.json")
    try:
        trained_k, height, width = int(meta["keyframes"]), int(meta["height"]), int(meta["width"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(
            f"{dirs['generator'] / 'meta.json'}: no usable {err} (keyframes, height and width: written "
            "by train_generator; a damaged folder? retrain or pull it again)"
        ) from None
    if trained_k < 2 or height < 1 or width < 1:
        raise InputError(
            f"{dirs['generator'] / 'meta.json'}: keyframes={trained_k}, height={height}, width={width}: "
            "not what train_generator writes (a damaged folder? retrain or pull it again)"
        )
    try:
        k = trained_k if ratio is None else keyframe_count(ratio, frames)
    except ValueError as err:  # a ratio outside (0, 1], or frames - 1 not a multiple of 8
        raise InputError(f"--ratio={ratio} --frames={frames}: {err}") from None
    if k > frames:
        raise InputError(
            f"--frames={frames}: fewer frames than the {k} key frames to generate; pass --frames >= {k}"
            + (" or a --ratio" if ratio is None else "")
        )
    cfg = cfg or RolloutConfig()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    models = KeyWorld.load(dirs["vae"], dirs["generator"], dirs["gap"], dirs["interp"], device, cfg)
    fitted = fit_image(image, height, width)
    result = predict(models, fitted, instruction, k, frames, cfg, seed)
    record = {
        "instruction": instruction,
        "image": str(image_path),
        "image_size": list(image.shape[:2]),
        "model_size": [height, width],
        "keyframes": k,
        "frames": frames,
        "trained_keyframes": trained_k,
        "keyframe_positions": result.positions.tolist(),
        "gaps": np.diff(result.positions).tolist(),
        "seconds": {c: round(s, 4) for c, s in result.seconds.items()},
        "sampling_steps": cfg.num_inference_steps,
        "guidance_scale": cfg.guidance_scale,
        "seed": seed,
        "models": str(models_dir),
        "device": str(device),
        **(provenance or {}),
    }
    with atomic_files(out, OUTPUTS) as staging:  # the three land together, or the previous three stay
        write_h264(
            staging / "video.mp4",
            labelled_panels([result.video], ["KeyWorld"], keyframes=[result.positions]),
            fps=PrepareConfig().fps,
        )  # the rate prepared episodes are resampled to (paper: 16 Hz)
        sheet = contact_sheet(result.video, [result.positions])  # tiles labelled with their frame numbers
        (staging / "keyframes.png").write_bytes(cv2.imencode(".png", sheet)[1].tobytes())
        write_json(staging / "prediction.json", record)
    return record
