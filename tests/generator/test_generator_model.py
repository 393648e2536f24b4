"""Key-frame generator at toy sizes: the CogVideoX I2V recipe's shapes, learning, the pipeline, and the full
profile's code path (patch_size_t=2 + ofs, a T5 encoder, loading a checkpoint folder, DeepSpeed config)."""

import numpy as np
import pytest
import torch

from conftest import REPO
from kw.config import ConfigError
from kw.errors import InputError
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.model import (
    CachedClips,
    GeneratorLoss,
    build_scheduler,
    build_transformer,
    cache_clips,
    ImageGuided,
    change_weights,
    image_guided,
    make_pipeline,
    noisy_condition,
    pad_for_patch_t,
)
from kw.generator.text import TextEncoder
from kw.generator.vae import build_vae, decode_latents, encode_video

VAE = VaeConfig(block_out_channels=[4, 8, 8], norm_num_groups=4)
TOY = dict(num_attention_heads=2, attention_head_dim=16, num_layers=1, time_embed_dim=16, max_text_tokens=8)
TEXT_DIM = 12


def _setup(patch_size_t=0, frames=9, n=4):
    torch.manual_seed(0)
    cfg = GeneratorConfig(patch_size_t=patch_size_t, ofs_embedding=bool(patch_size_t), **TOY)
    vae = build_vae(VAE).eval()
    clips = [np.random.default_rng(i).integers(0, 256, (frames, 16, 16, 3), dtype=np.uint8) for i in range(n)]
    cache = cache_clips(vae, clips, cfg, seed=0, patch_size_t=patch_size_t)
    transformer = build_transformer(cfg, vae.config.latent_channels, TEXT_DIM, 16, 16, frames, 4)
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg))
    prompts = torch.randn(2, 8, TEXT_DIM)
    data = CachedClips(cache, prompts, np.arange(n) % 2)
    return cfg, vae, transformer, pipe, data


def _batch(data):
    return {k: torch.stack([data[i][k] for i in range(len(data))]) for k in data[0]}


@pytest.mark.parametrize("patch_size_t,latent_frames", [(0, 3), (2, 4)])
def test_cached_latents_follow_the_i2v_layout(patch_size_t, latent_frames):
    _, vae, transformer, _, data = _setup(patch_size_t)
    item = data[0]
    c = vae.config.latent_channels
    assert item["latent_mean"].shape == (latent_frames, c, 4, 4) == item["image_latents"].shape
    assert item["image_latents"][0].abs().sum() > 0 and not item["image_latents"][1:].any()  # [image, 0, ...]
    assert transformer.config.in_channels == 2 * c  # noisy latents + conditioning, on channels
    if patch_size_t:  # the repeated first latent frame the 1.5 pipeline discards
        assert torch.equal(item["latent_mean"][0], item["latent_mean"][1])


def test_pad_for_patch_t():
    x = torch.arange(3.0).view(1, 3, 1)
    assert pad_for_patch_t(x, 2).flatten().tolist() == [0, 0, 1, 2]
    assert pad_for_patch_t(x, 0).shape == x.shape


@pytest.mark.parametrize("patch_size_t", [0, 2])
def test_a_few_steps_reduce_the_loss_on_a_fixed_batch(patch_size_t):
    cfg, _, transformer, pipe, data = _setup(patch_size_t)
    loss = GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)
    batch = _batch(data)

    def evaluate():
        torch.manual_seed(123)  # the same noise and timesteps each time
        with torch.no_grad():
            return float(loss(transformer, batch))

    before = evaluate()
    opt = torch.optim.AdamW(transformer.parameters(), lr=2e-3)
    for step in range(60):
        torch.manual_seed(step)
        opt.zero_grad()
        loss(transformer, batch).backward()
        opt.step()
    assert evaluate() < 0.8 * before


@pytest.mark.parametrize("train_timesteps, expected", [([999, 1000], {999}), ([250, 260], set(range(250, 260)))])
def test_training_draws_timesteps_from_the_configured_range(train_timesteps, expected):
    """``model.train_timesteps``: the range the loss draws t from ([999, 1000) is what one sampling step from pure
    noise evaluates); the default [0, 1000) draws exactly what CogVideoX's SFT draws."""
    cfg, _, transformer, pipe, data = _setup()
    seen = []
    forward = transformer.forward
    transformer.forward = lambda *a, **k: (seen.extend(k["timestep"].tolist()), forward(*a, **k))[1]
    loss = GeneratorLoss(
        pipe, GeneratorConfig(**{**TOY, "train_timesteps": train_timesteps}), torch.zeros(8, TEXT_DIM), 16, 16
    )
    for step in range(40):
        loss(transformer, _batch(data))
    assert set(seen) == expected  # 160 draws: every value of the range, nothing outside it
    seen.clear()
    batch = _batch(data)
    torch.manual_seed(5)
    GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)(transformer, batch)
    torch.manual_seed(5)
    torch.randn_like(batch["latent_std"]), torch.rand(len(data))  # the posterior and text-dropout draws come first
    assert seen == torch.randint(0, 1000, (len(data),)).tolist()
    with pytest.raises(ConfigError, match=r"model.train_timesteps=\[5, 5\]: expected \[lo, hi\]"):
        GeneratorConfig(train_timesteps=[5, 5])


def test_pipeline_generates_k_frames_from_text_and_first_frame():
    cfg, _, transformer, pipe, _ = _setup(2)
    out = pipe(
        image=torch.rand(1, 3, 16, 16),
        prompt_embeds=torch.randn(1, 8, TEXT_DIM),
        negative_prompt_embeds=torch.zeros(1, 8, TEXT_DIM),
        height=16,
        width=16,
        num_frames=9,
        num_inference_steps=2,
        guidance_scale=2.0,
        output_type="pt",
        generator=torch.Generator().manual_seed(0),
    ).frames
    assert out.shape == (1, 9, 3, 16, 16) and 0 <= float(out.min()) and float(out.max()) <= 1


def test_vae_round_trip_shapes():
    vae = build_vae(VAE).eval()
    with torch.no_grad():
        z = encode_video(vae, torch.rand(1, 3, 17, 16, 16) * 2 - 1)
        assert z.shape == (1, 5, 4, 4, 4)
        assert decode_latents(vae, z).shape == (1, 3, 17, 16, 16)


def test_full_path_loads_a_checkpoint_folder_with_a_t5_encoder(tmp_path):
    """The full profile's loaders on a CogVideoX-layout folder holding tiny random weights."""
    from transformers import T5Config, T5EncoderModel

    from kw.generator.text import minilm_folder
    from transformers import AutoTokenizer

    root = tmp_path / "CogVideoX-toy"
    cfg, vae, transformer, pipe, _ = _setup(2)
    transformer.save_pretrained(root / "transformer")
    vae.save_pretrained(root / "vae")
    pipe.scheduler.save_pretrained(root / "scheduler")
    T5EncoderModel(
        T5Config(vocab_size=30522, d_model=TEXT_DIM, d_kv=4, d_ff=16, num_layers=1, num_heads=2)
    ).save_pretrained(root / "text_encoder")
    AutoTokenizer.from_pretrained(minilm_folder()).save_pretrained(root / "tokenizer")  # no T5 vocab offline

    full = GeneratorConfig(pretrained=str(root), text_encoder="t5", patch_size_t=2, ofs_embedding=True, **TOY)
    loaded = build_transformer(full, 4, TEXT_DIM, 16, 16, 9, 4)
    assert loaded.config.patch_size_t == 2 and loaded.config.ofs_embed_dim == 16
    inputs = dict(
        hidden_states=torch.randn(1, 4, 8, 4, 4),
        encoder_hidden_states=torch.randn(1, 8, TEXT_DIM),
        timestep=torch.tensor([10]),
        ofs=torch.tensor([2.0]),
        image_rotary_emb=pipe._prepare_rotary_positional_embeddings(16, 16, 4, "cpu"),
        return_dict=False,
    )
    # save -> load round trip: the same weights, bit for bit, and the same outputs up to float rounding (on some
    # CPUs oneDNN picks other kernels for the loaded tensors' memory layout, which moves the last bits)
    expected = transformer.state_dict()
    assert all(torch.equal(expected[name], value) for name, value in loaded.state_dict().items())
    with torch.no_grad():
        torch.testing.assert_close(transformer.eval()(**inputs)[0], loaded.eval()(**inputs)[0], rtol=1e-5, atol=1e-6)
    vae_loaded = build_vae(VaeConfig(pretrained=str(root))).eval()
    text = TextEncoder("t5", 8, str(root))
    embeds = text.encode(["pick up the red cube"])
    assert embeds.shape == (1, 8, TEXT_DIM) and text.dim == TEXT_DIM
    x = torch.rand(1, 3, 1, 16, 16)
    with torch.no_grad():
        assert torch.equal(vae.encode(x).latent_dist.mean, vae_loaded.encode(x).latent_dist.mean)
    assert build_scheduler(full).config.prediction_type == "v_prediction"
    with pytest.raises(InputError, match=r"train_generator.model.pretrained=.*missing.*\(transformer/\).*not found"):
        build_transformer(GeneratorConfig(pretrained=str(tmp_path / "missing"), **TOY), 4, TEXT_DIM, 16, 16, 9, 4)
    # a folder with only a pickle checkpoint is refused, not unpickled
    (tmp_path / "pickled" / "transformer").mkdir(parents=True)
    (tmp_path / "pickled" / "transformer" / "config.json").write_text("{}")
    (tmp_path / "pickled" / "transformer" / "diffusion_pytorch_model.bin").write_bytes(b"not loaded")
    with pytest.raises(InputError, match="only pickle checkpoints"):
        build_transformer(GeneratorConfig(pretrained=str(tmp_path / "pickled"), **TOY), 4, TEXT_DIM, 16, 16, 9, 4)


def test_minilm_encoder_gives_distinct_prompt_states():
    text = TextEncoder("minilm", 16)
    a, b = text.encode(["pick up the red cube", "stack the blue cube on the red cube"])
    assert a.shape == (16, 384) and float((a - b).abs().mean()) > 0.01


def test_deepspeed_zero2_config_parses():
    from accelerate.commands.config.config_args import load_config_from_file

    cfg = load_config_from_file(str(REPO / "conf" / "accelerate" / "deepspeed_zero2.yaml"))
    assert cfg.distributed_type.value == "DEEPSPEED" and cfg.deepspeed_config["zero_stage"] == 2
    assert cfg.mixed_precision == "bf16"


def test_x0_prediction_of_the_residual_is_what_the_loss_and_the_sampler_use():
    """With ``prediction_type=sample`` the scheduler treats the output as x0; with ``residual`` the target is the
    clip minus the repeated image latent, so a model that outputs exactly that has zero loss."""
    torch.manual_seed(0)
    cfg = GeneratorConfig(image_conditioning="repeat", residual=True, prediction_type="sample", **TOY)
    vae = build_vae(VAE).eval()
    clips = [np.random.default_rng(i).integers(0, 256, (9, 16, 16, 3), dtype=np.uint8) for i in range(2)]
    cache = cache_clips(vae, clips, cfg, seed=0)
    transformer = build_transformer(cfg, vae.config.latent_channels, TEXT_DIM, 16, 16, 9, 4)
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg), image_conditioning="repeat", residual=True)
    assert pipe.scheduler.config.prediction_type == "sample"
    batch = {k: v for k, v in cache.items()}
    batch["latent_std"] = torch.zeros_like(batch["latent_std"])  # the target is then exactly the mean
    batch["prompt_embeds"] = torch.zeros(2, 8, TEXT_DIM)
    target = batch["latent_mean"] - batch["image_latents"]
    transformer.forward = lambda **kw: (target,)
    loss = GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)
    assert float(loss(transformer, batch)) == 0.0
    transformer.forward = lambda **kw: (batch["latent_mean"],)  # the clip itself is not the residual target
    assert float(loss(transformer, batch)) > 0.0


def test_pure_noise_share_draws_that_share_at_t_999():
    """``model.pure_noise_share``: that share of the draws is t = 999 (what one sampling step evaluates), the rest
    comes from ``train_timesteps`` as before."""
    _, _, transformer, pipe, data = _setup()
    seen = []
    forward = transformer.forward
    transformer.forward = lambda *a, **k: (seen.extend(k["timestep"].tolist()), forward(*a, **k))[1]
    cfg = GeneratorConfig(**{**TOY, "train_timesteps": [100, 200], "pure_noise_share": 0.5})
    loss = GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)
    torch.manual_seed(0)
    for _ in range(40):
        loss(transformer, _batch(data))
    top = sum(t == 999 for t in seen)
    assert set(seen) - {999} <= set(range(100, 200)) and 0.35 < top / len(seen) < 0.65, (top, len(seen))
    with pytest.raises(ConfigError, match="pure_noise_share"):
        GeneratorConfig(pure_noise_share=1.5)


@pytest.mark.parametrize("weighting", ["v", "x0"])
def test_loss_weighting_weighs_each_noise_level_as_configured(weighting):
    """``model.loss_weighting``: ``v`` is x0's squared error times ``1 / (1 - alpha_bar[t])`` (CogVideoX's v-loss);
    ``x0`` the plain mean squared error at every level."""
    _, vae, transformer, _, data = _setup()
    cfg = GeneratorConfig(
        **{
            **TOY,
            "prediction_type": "sample",
            "train_timesteps": [10, 11],
            "loss_weighting": weighting,
            "text_dropout": 0.0,
        }
    )
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg))
    batch = _batch(data)
    batch["latent_std"] = torch.zeros_like(batch["latent_std"])
    target = batch["latent_mean"]
    transformer.forward = lambda **kw: (target + 1.0,)  # x0 off by 1 everywhere: squared error 1
    loss = GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)
    expected = 1.0 if weighting == "x0" else float(1 / (1 - pipe.scheduler.alphas_cumprod[10]))
    assert float(loss(transformer, batch)) == pytest.approx(expected, rel=1e-5)
    assert expected > 10 or weighting == "x0"  # nearly clean levels weigh far more under v
    with pytest.raises(ConfigError, match="loss_weighting"):
        GeneratorConfig(loss_weighting="snr")


def test_condition_noise_is_one_fresh_draw_per_clip_on_its_present_frames():
    first = torch.randn(2, 1, 4, 3, 3)
    repeated, padded = first.repeat(1, 5, 1, 1, 1), torch.cat([first, torch.zeros(2, 4, 4, 3, 3)], 1)
    assert noisy_condition(repeated, 0.0) is repeated
    torch.manual_seed(0)
    a = noisy_condition(repeated, 0.5)
    torch.manual_seed(0)
    assert torch.equal(noisy_condition(repeated, 0.5), a)  # the step's seed decides the draw
    assert all(torch.equal(a[:, 0], a[:, i]) for i in range(5))  # the same noise on every copy of the frame
    assert not torch.equal(a[0] - repeated[0], a[1] - repeated[1])  # and another per clip
    assert 0.3 < float((a - repeated).std()) < 0.7
    b = noisy_condition(padded, 0.5)
    assert torch.equal(b[:, 1:], padded[:, 1:]) and not torch.equal(b[:, 0], padded[:, 0])  # padding stays zero


def test_image_guidance_blends_the_model_with_and_without_its_first_frame():
    torch.manual_seed(0)
    cfg = GeneratorConfig(**TOY)
    transformer = build_transformer(cfg, 4, TEXT_DIM, 16, 16, 9, 4).eval()
    pipe = make_pipeline(build_vae(VAE).eval(), transformer, build_scheduler(cfg))
    hidden = torch.randn(2, 4, 8, 4, 4)  # noisy latents (4 channels), then the conditioning (4 channels)
    inputs = dict(
        encoder_hidden_states=torch.randn(2, 8, TEXT_DIM),
        timestep=torch.tensor([999, 999]),
        image_rotary_emb=pipe._prepare_rotary_positional_embeddings(16, 16, 4, "cpu"),
        return_dict=False,
    )
    free = torch.cat([hidden[:, :, :4], torch.zeros_like(hidden[:, :, 4:])], 2)
    with torch.no_grad():
        conditioned = transformer(hidden_states=hidden, **inputs)[0]
        unconditioned = transformer(hidden_states=free, **inputs)[0]
        outputs = {w: ImageGuided(transformer, w)(hidden_states=hidden, **inputs)[0] for w in (1.0, 0.0, 0.5)}
    assert not torch.allclose(conditioned, unconditioned)  # the conditioning channels matter
    torch.testing.assert_close(outputs[1.0], conditioned, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(outputs[0.0], unconditioned, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(outputs[0.5], (conditioned + unconditioned) / 2, rtol=1e-5, atol=1e-5)
    guided = ImageGuided(transformer, 0.5)
    assert guided.config is transformer.config and guided.dtype == transformer.dtype  # what the pipeline reads
    assert image_guided(transformer, 1.0, 0.0, "gen") is transformer
    assert isinstance(image_guided(transformer, 0.5, 0.25, "gen"), ImageGuided)
    with pytest.raises(
        InputError,
        match=r"rollout.image_guidance=0.5: the generator in gen was trained with "
        r"image_dropout 0",
    ):
        image_guided(transformer, 0.5, 0.0, "gen")


def test_image_dropout_zeroes_the_conditioning_of_that_share_of_clips():
    _, vae, transformer, _, data = _setup()
    batch = _batch(data)
    seen, c = [], vae.config.latent_channels
    transformer.forward = lambda **kw: (seen.append(kw["hidden_states"][:, :, c:]) or kw["hidden_states"][:, :, :c],)
    for share in (0.0, 0.999):
        torch.manual_seed(0)
        cfg = GeneratorConfig(**{**TOY, "image_dropout": share})
        GeneratorLoss(make_pipeline(vae, transformer, build_scheduler(cfg)), cfg, torch.zeros(8, TEXT_DIM), 16, 16)(
            transformer, batch
        )
    assert torch.equal(seen[0], batch["image_latents"]) and not seen[1].any()


def test_change_weights_favour_the_latents_that_move_away_from_the_first_frame():
    first = torch.zeros(1, 1, 2, 1, 2)
    latents = torch.zeros(1, 2, 2, 1, 2)
    latents[0, 1, :, 0, 1] = 3.0  # one latent of four moves (by 3 in both channels); the rest stay put
    weights = change_weights(latents, first, strength=2.0)
    # distances 0, 0, 0, 3 (channel mean), their mean 0.75: weights 1 + 2 * d / 0.75
    assert weights.shape == (1, 2, 1, 1, 2)
    assert weights.flatten().tolist() == [1.0, 1.0, 1.0, 9.0]
    assert change_weights(latents, first, strength=0.0).flatten().tolist() == [1.0]
    with pytest.raises(ConfigError, match="change_weight"):
        GeneratorConfig(change_weight=-1.0)


def test_the_loss_with_change_weights_counts_a_miss_where_the_scene_changes_more():
    _, vae, transformer, _, data = _setup()
    batch = _batch(data)
    batch["latent_std"] = torch.zeros_like(batch["latent_std"])
    target = batch["latent_mean"]
    errors = {}
    for strength in (0.0, 4.0):
        cfg = GeneratorConfig(
            **{
                **TOY,
                "prediction_type": "sample",
                "loss_weighting": "x0",
                "text_dropout": 0.0,
                "change_weight": strength,
            }
        )
        pipe = make_pipeline(vae, transformer, build_scheduler(cfg))
        loss = GeneratorLoss(pipe, cfg, torch.zeros(8, TEXT_DIM), 16, 16)
        moved = change_weights(target, batch["image_latents"][:, :1], 1.0) > 1.0  # above its clip's mean change
        transformer.forward = lambda **kw: (target + moved.float(),)  # wrong exactly where the scene changes most
        errors[strength] = float(loss(transformer, batch))
    assert errors[4.0] > 2 * errors[0.0] > 0


@pytest.mark.parametrize("ours", [False, True])
def test_dropout_reaches_the_transformer_and_is_off_in_eval(ours):
    """``model.dropout``: the transformer's attention and feed-forward dropout (diffusers' ``dropout``), in our
    wrapper and in the plain model alike: two training-mode calls differ, eval-mode calls do not."""
    extra = {"pooled_text": True} if ours else {}
    cfg = GeneratorConfig(**{**TOY, "dropout": 0.5, **extra})
    torch.manual_seed(0)
    transformer = build_transformer(cfg, 4, TEXT_DIM, 16, 16, 9, 4)
    inputs = dict(
        hidden_states=torch.randn(1, 3, 8, 4, 4),
        encoder_hidden_states=torch.randn(1, 8, TEXT_DIM),
        timestep=torch.tensor([500]),
        return_dict=False,
    )
    transformer.train()
    assert not torch.equal(transformer(**inputs)[0], transformer(**inputs)[0])
    transformer.eval()
    assert torch.equal(transformer(**inputs)[0], transformer(**inputs)[0])
    with pytest.raises(ConfigError, match="model.dropout"):
        GeneratorConfig(dropout=1.0)
    with pytest.raises(ConfigError, match="model.dropout"):
        GeneratorConfig(dropout=0.1, pretrained="/models/cogvideox")
