"""LoRA fine-tuning of the generator (kw.generator.lora) at toy size: only the adapter trains, the run resumes
exactly, and the saved adapter on top of the base transformer is the trained model."""

import json

import pytest
import torch
from safetensors import safe_open

from kw.config import ConfigError
from kw.generator.config import GeneratorConfig
from kw.generator.lora import ADAPTER, load_generator, save_generator, trainable_parameters
from kw.generator.model import GeneratorLoss, build_scheduler, build_transformer, make_pipeline
from kw.training.config import LoopConfig
from kw.training.run import train_and_save
from test_generator_model import TEXT_DIM, TOY, _setup


@pytest.fixture
def base(tmp_path):
    """A toy 'pretrained' checkpoint folder: transformer/ and scheduler/, as CogVideoX's."""
    _, vae, transformer, pipe, data = _setup(0)
    root = tmp_path / "CogVideoX-toy"
    transformer.save_pretrained(root / "transformer")
    pipe.scheduler.save_pretrained(root / "scheduler")
    return root, vae, data


def _train(root, vae, data, out, ckpt, steps, stop_after=None):
    cfg = GeneratorConfig(pretrained=str(root), lora_rank=4, **TOY)
    torch.manual_seed(0)  # the adapter's initialisation (train_generator seeds it with loop.seed)
    transformer = build_transformer(cfg, 4, TEXT_DIM, 16, 16, 9, 4)
    loss = GeneratorLoss(make_pipeline(vae, transformer, build_scheduler(cfg)), cfg, torch.zeros(8, TEXT_DIM), 16, 16)
    loop = LoopConfig(steps=steps, batch_size=2, lr=5e-3, checkpoint_every=2, log_every=1)
    if stop_after is not None:  # fit alone (no model folder), possibly interrupted
        from kw.training.loop import fit

        fit(transformer, loss, data, loop, ckpt, "fp", stop_after=stop_after)
        return cfg, transformer, None
    result = train_and_save(
        "train_generator",
        transformer,
        loss,
        data,
        cfg,
        loop,
        [],
        out,
        ckpt,
        out.parent / "live",
        save=lambda folder, m: save_generator(folder, m, cfg),
    )
    return cfg, transformer, result


def _output(transformer):
    torch.manual_seed(7)
    inputs = dict(
        hidden_states=torch.randn(1, 3, 8, 4, 4),
        encoder_hidden_states=torch.randn(1, 8, TEXT_DIM),
        timestep=torch.tensor([10]),
        return_dict=False,
    )
    with torch.no_grad():
        return transformer.eval()(**inputs)[0]


def test_lora_trains_only_the_adapter_and_round_trips(base, tmp_path):
    root, vae, data = base
    cfg, transformer, result = _train(root, vae, data, tmp_path / "gen", tmp_path / "ckpt", steps=6)
    total = sum(p.numel() for p in transformer.parameters())
    assert 0 < trainable_parameters(transformer) < 0.2 * total
    assert result.losses[-1]["loss"] < result.losses[0]["loss"]
    from diffusers import CogVideoXTransformer3DModel

    pristine = CogVideoXTransformer3DModel.from_pretrained(root / "transformer")
    assert not torch.allclose(_output(pristine), _output(transformer))  # the adapter changed the model
    files = sorted(p.relative_to(tmp_path / "gen").as_posix() for p in (tmp_path / "gen").rglob("*") if p.is_file())
    assert files == ["config.json", "loss.png", "meta.json", f"{ADAPTER}/pytorch_lora_weights.safetensors"]
    with safe_open(str(tmp_path / "gen" / ADAPTER / "pytorch_lora_weights.safetensors"), "pt") as f:
        keys = list(f.keys())
    assert keys and all("lora_A" in k or "lora_B" in k for k in keys)  # the adapter alone, not the base
    assert json.loads((tmp_path / "gen" / "config.json").read_text())["pretrained"] == str(root)
    loaded = load_generator(tmp_path / "gen")  # base from `pretrained` + adapter, merged
    assert torch.allclose(_output(loaded), _output(transformer), atol=1e-5)
    assert all(not p.requires_grad for p in loaded.parameters())


def test_an_interrupted_lora_run_resumes_exactly(base, tmp_path):
    root, vae, data = base
    _, whole, _ = _train(root, vae, data, None, tmp_path / "ca", steps=6, stop_after=6)
    _train(root, vae, data, None, tmp_path / "cb", steps=6, stop_after=3)  # killed after step 3 (checkpoint 2)
    _, resumed, _ = _train(root, vae, data, None, tmp_path / "cb", steps=6, stop_after=6)
    assert sorted(p.name for p in (tmp_path / "cb").iterdir()) == ["step_4", "step_6"]  # resumed, not restarted
    for (name, a), b in zip(whole.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), name


def test_a_half_precision_base_trains_a_float32_adapter(base):
    root, _, _ = base
    cfg = GeneratorConfig(pretrained=str(root), lora_rank=4, lora_base_dtype="bfloat16", **TOY)
    transformer = build_transformer(cfg, 4, TEXT_DIM, 16, 16, 9, 4)
    trainable = [p for p in transformer.parameters() if p.requires_grad]
    frozen = [p for p in transformer.parameters() if not p.requires_grad]
    assert trainable and all(p.dtype == torch.float32 for p in trainable)  # updates that do not round away
    assert all(p.dtype == torch.bfloat16 for p in frozen)


def test_lora_needs_a_pretrained_transformer():
    with pytest.raises(ConfigError, match="LoRA adapts a pretrained transformer"):
        GeneratorConfig(lora_rank=8)
