"""Model folders load without unpickling, at run time: every folder a toy run writes is loaded the way rollout and
``kw predict`` load it (``kw.rollout.pipeline.KeyWorld.load``) with ``pickle`` and ``torch.load`` patched to raise, so a
loader that slipped past tests/test_security.py's scan fails here.

Two runs, one training step each: the smoke profile's (VAE, transformer, gap estimator, FILM, MiniLM text encoder)
and the full profile's layout (a LoRA adapter over a pretrained CogVideoX folder: ``transformer/``, ``vae/``,
``text_encoder/`` (T5), ``tokenizer/``, ``scheduler/``). Training resume is out of scope: accelerate reads its own
optimizer checkpoints with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import _pickle
import importlib.util
import json
import pickle
import shutil
from pathlib import Path

import pytest
import torch
import yaml

from kw.errors import run_stage
from kw.generator.config import GeneratorConfig
from kw.tools.params import compose_params
from kw.weights import PICKLE_SUFFIXES

REPO = Path(__file__).resolve().parents[1]
TRAIN = {  # stage: positional arguments (relative to the run folder)
    "train_vae": ["prepared", "vae", "ck/vae", "live/vae"],
    "train_gap": ["prepared", "keyframes", "gap", "ck/gap", "live/gap"],
    "train_interp": ["prepared", "keyframes", "interp", "ck/interp", "live/interp"],
    "train_generator": ["prepared", "keyframes", "vae", "generator", "ck/generator", "live/generator", "raw"],
}
FULL = {  # the full profile's layout: the VAE recorded from the checkpoint, a LoRA generator over it
    "train_vae": ["prepared", "vae_full", "ck/vae_full", "live/vae_full"],
    "train_generator": [
        "prepared",
        "keyframes",
        "vae_full",
        "generator_lora",
        "ck/generator_lora",
        "live/generator_lora",
        "raw",
    ],
}


def _stage(name: str, argv: list) -> None:
    spec = importlib.util.spec_from_file_location(f"stage_{name}", REPO / "stages" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    run_stage(name, module.main, argv)


def _params(run: Path, params: dict) -> None:
    (run / "params.yaml").write_text(yaml.safe_dump(params))


@pytest.fixture(scope="module")
def toy_run(keyframed, tmp_path_factory) -> Path:
    """A run folder with the model folders of both runs."""
    run = tmp_path_factory.mktemp("no-pickle")
    for name in ("prepared", "keyframes"):
        shutil.copytree(keyframed[name], run / name)
    params = yaml.safe_load(compose_params(["profile=smoke", "keyframe_ratio=0.2"], REPO / "conf"))
    for section in TRAIN:
        params[section]["loop"].update(steps=1, checkpoint_every=1, batch_size=1)
    params["train_vae"]["model"].update(pca_frames=4, clip_frames=1)  # the latent scale from 4 frames, not 512
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(run)
        _params(run, params)
        for name, argv in TRAIN.items():
            _stage(name, argv)
        base = run / "CogVideoX-toy"  # a pretrained checkpoint folder in CogVideoX's layout
        shutil.copytree(run / "generator" / "transformer", base / "transformer")
        shutil.copytree(run / "vae" / "vae", base / "vae")
        from transformers import AutoTokenizer, T5Config, T5EncoderModel

        from kw.generator.model import build_scheduler
        from kw.generator.text import minilm_folder

        build_scheduler(GeneratorConfig()).save_pretrained(base / "scheduler")
        width = json.loads((base / "transformer" / "config.json").read_text())["text_embed_dim"]
        T5EncoderModel(
            T5Config(vocab_size=30522, d_model=width, d_kv=8, d_ff=32, num_layers=1, num_heads=2)
        ).save_pretrained(base / "text_encoder")
        AutoTokenizer.from_pretrained(minilm_folder(), local_files_only=True).save_pretrained(base / "tokenizer")
        params["train_vae"]["model"]["pretrained"] = str(base)
        params["train_generator"]["model"].update(pretrained=str(base), lora_rank=4, text_encoder="t5")
        _params(run, params)
        for name, argv in FULL.items():
            _stage(name, argv)
    return run


def _refuse_unpickling(monkeypatch) -> list:
    """Patch every pickle entry point (and ``torch.load``) to raise; returns the list of calls, so that a library
    that catches the AssertionError and falls back is caught too."""
    calls = []

    def refuse(*args, **kwargs):
        calls.append(args[:1])
        raise AssertionError("a model folder was unpickled")

    class Refused(pickle.Unpickler):
        def __init__(self, *args, **kwargs):
            refuse(*args)

    for module in (pickle, _pickle):
        for name in ("load", "loads"):
            monkeypatch.setattr(module, name, refuse)
        monkeypatch.setattr(module, "Unpickler", Refused)
    for module, name in ((torch, "load"), (torch.serialization, "load"), (torch.jit, "load")):
        monkeypatch.setattr(module, name, refuse)
    return calls


@pytest.mark.parametrize("vae, generator, text", [("vae", "generator", "minilm"), ("vae_full", "generator_lora", "t5")])
def test_every_model_folder_loads_with_unpickling_refused(toy_run, monkeypatch, vae, generator, text):
    from kw.rollout.pipeline import KeyWorld

    folders = [toy_run / f for f in (vae, generator, "gap", "interp", "CogVideoX-toy")]
    files = [p.relative_to(toy_run).as_posix() for f in folders for p in f.rglob("*") if p.is_file()]
    weights = "transformer_lora" if generator.endswith("lora") else "transformer"
    assert any(f.startswith(f"{generator}/{weights}/") and f.endswith(".safetensors") for f in files), files
    assert not [f for f in files if f.endswith(PICKLE_SUFFIXES)]
    monkeypatch.chdir(toy_run)
    calls = _refuse_unpickling(monkeypatch)
    with pytest.raises(AssertionError, match="unpickled"):
        pickle.loads(pickle.dumps(1))  # the guard is in place
    calls.clear()
    models = KeyWorld.load(vae, generator, "gap", "interp", torch.device("cpu"))
    assert models.text.kind == text
    assert models.text.encode(["pick up the red cube"]).shape == (1, 16, models.text.dim)
    assert models.predict_gaps(torch.zeros(1, 3, 3, 32, 32), 81).sum() == 80
    assert calls == []


def test_the_guard_catches_a_pickled_model_folder(toy_run, monkeypatch, tmp_path):
    from diffusers import AutoencoderKLCogVideoX

    AutoencoderKLCogVideoX.from_pretrained(toy_run / "vae" / "vae", use_safetensors=True).save_pretrained(
        tmp_path / "vae", safe_serialization=False
    )
    assert (tmp_path / "vae" / "diffusion_pytorch_model.bin").is_file()
    calls = _refuse_unpickling(monkeypatch)
    with pytest.raises((AssertionError, OSError)):  # diffusers re-raises the AssertionError as an OSError
        AutoencoderKLCogVideoX.from_pretrained(tmp_path / "vae", use_safetensors=False)
    assert calls


def test_a_text_encoder_kept_on_the_cpu_stays_out_of_the_pipeline_and_gives_the_same_key_frames(toy_run, monkeypatch):
    """``rollout.text_encoder_on_cpu``: T5 stays in host memory and out of the diffusers pipeline (which takes its
    execution device from its first module); the prompts' embeddings, and so the key frames, are the same."""
    from kw.rollout.config import RolloutConfig
    from kw.rollout.pipeline import KeyWorld

    monkeypatch.chdir(toy_run)
    frames = {}
    for on_cpu in (False, True):
        cfg = RolloutConfig(text_encoder_on_cpu=on_cpu, num_inference_steps=2)
        models = KeyWorld.load("vae_full", "generator_lora", "gap", "interp", torch.device("cpu"), cfg)
        assert models.text.kind == "t5" and next(models.text.model.parameters()).device.type == "cpu"
        assert (models.pipeline.text_encoder is None) == on_cpu
        first = torch.zeros(1, 3, 32, 32)
        frames[on_cpu] = models.generate_keyframes(first, ["pick up the red cube"], 9, cfg, [0])
    assert frames[True].shape == (1, 9, 3, 32, 32)
    assert torch.equal(frames[True], frames[False])
