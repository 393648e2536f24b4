"""The latent head lifts the linear output cap: a toy transformer whose tokens carry 4x more numbers than its width
fits a clip that diffusers' linear ``proj_out`` provably cannot (its best fit is bounded below by the energy beyond
the top-``width`` singular values of the target's tokens), and the head's model saves, loads and samples as the
plain one does."""

import pytest
import torch

from kw.generator.config import GeneratorConfig
from kw.generator.latent_head import KeyframeTransformer, patchify
from kw.generator.lora import load_generator, save_generator
from kw.generator.model import build_transformer

WIDTH, P, PT, C = 32, 2, 2, 16  # 2 x 2 x 2 x 16 = 128 numbers per token from 32
LATENT = (1, 8, C, 8, 8)  # 4 x 4 x 4 = 64 tokens
TEXT_DIM = 24


def toy_config(**fields) -> GeneratorConfig:
    """A two-layer, 32-wide generator config with ``fields`` set."""
    shape = dict(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=2,
        time_embed_dim=32,
        patch_size=P,
        patch_size_t=PT,
        max_text_tokens=4,
    )
    return GeneratorConfig(**(shape | fields))


def toy(head_kind: str = "", head_channels: int = 0, pooled_text: bool = False) -> torch.nn.Module:
    cfg = toy_config(head_kind=head_kind or "conv", head_channels=head_channels, pooled_text=pooled_text)
    torch.manual_seed(0)
    return build_transformer(cfg, C, TEXT_DIM, 8 * 4, 8 * 4, 16, 4)


def linear_floor(target: torch.Tensor) -> float:
    """Lowest mean squared error any affine map from a ``WIDTH``-wide state per token can reach on ``target``:
    the centred token matrix's energy beyond its top ``WIDTH`` singular values."""
    tokens = patchify(target, P, PT)[0].double()
    s = torch.linalg.svdvals(tokens - tokens.mean(0))
    return float((s[WIDTH:] ** 2).sum() / target.numel())


def fit(model, inputs, text, target, steps: int) -> float:
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    t = torch.tensor([999])
    for _ in range(steps):
        out = model(hidden_states=inputs, encoder_hidden_states=text, timestep=t, return_dict=False)[0]
        loss = (out - target).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float(
            (model(hidden_states=inputs, encoder_hidden_states=text, timestep=t, return_dict=False)[0] - target)
            .square()
            .mean()
        )


@pytest.fixture(scope="module")
def problem():
    g = torch.Generator().manual_seed(1)
    target = torch.randn(*LATENT, generator=g)
    inputs = torch.randn(LATENT[0], LATENT[1], 2 * C, *LATENT[3:], generator=g)  # noisy + conditioning latents
    text = torch.randn(1, 4, TEXT_DIM, generator=g)
    return inputs, text, target


def test_the_linear_head_stays_above_its_rank_floor(problem):
    inputs, text, target = problem
    floor = linear_floor(target)
    assert floor > 0.15  # the cap is real: a fifth of the energy of 64 random 128-number tokens is beyond rank 32
    assert fit(toy(), inputs, text, target, 300) >= 0.99 * floor


@pytest.mark.parametrize("kind, channels", [("token", 256), ("conv", 32)])
def test_a_latent_head_fits_below_the_linear_floor(problem, kind, channels):
    inputs, text, target = problem
    assert fit(toy(kind, channels), inputs, text, target, 300) < 0.25 * linear_floor(target)


def test_patchify_inverts_the_transformers_unpatchify():
    z = torch.randn(2, 6, C, 8, 8)
    tokens = patchify(z, P, PT)  # (2, 3 * 4 * 4, 128)
    back = tokens.reshape(2, 3, 4, 4, C, PT, P, P).permute(0, 1, 5, 4, 2, 6, 3, 7).flatten(6, 7).flatten(4, 5)
    torch.testing.assert_close(back.flatten(1, 2), z, rtol=0, atol=0)


@pytest.mark.parametrize("kind, pooled", [("token", True), ("conv", False)])
def test_the_head_starts_as_the_plain_transformer_and_round_trips(tmp_path, kind, pooled):
    model = toy(kind, 16, pooled)
    assert isinstance(model, KeyframeTransformer)
    plain = toy()
    plain.load_state_dict(
        {
            k.removeprefix("transformer."): v
            for k, v in model.state_dict().items()
            if k.startswith("transformer.") and ".mlp." not in k and "proj_out.linear" not in k and "cond_proj" not in k
        }
        | (
            {
                "proj_out.weight": model.transformer.proj_out.linear.weight,
                "proj_out.bias": model.transformer.proj_out.linear.bias,
            }
            if kind == "token"
            else {}
        )
    )
    x, text = torch.randn(1, 4, 2 * C, 8, 8), torch.randn(1, 4, TEXT_DIM)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([500]), return_dict=False)
    with torch.no_grad():
        torch.testing.assert_close(model(**call)[0], plain(**call)[0])
        for p in model.parameters():  # leave the zero start, so the round trip carries the head's weights too
            p.add_(0.01 * torch.randn_like(p))
        save_generator(tmp_path, model, GeneratorConfig(head_channels=16, head_kind=kind, pooled_text=pooled))
        loaded = load_generator(tmp_path)
        assert type(loaded) is KeyframeTransformer and loaded.config.head_kind == kind
        assert loaded.config.pooled_text == pooled
        saved = model.state_dict()
        assert (
            all(torch.equal(v, saved[k]) for k, v in loaded.state_dict().items())
            and loaded.state_dict().keys() == saved.keys()
        )
        # oneDNN may pick other kernels for the loaded tensors (last bits): equal weights, outputs to rounding
        torch.testing.assert_close(loaded(**call)[0], model.eval()(**call)[0])


def test_the_pooled_prompt_enters_the_timestep_embedding():
    model = toy(pooled_text=True)
    call = dict(
        hidden_states=torch.randn(1, 4, 2 * C, 8, 8),
        encoder_hidden_states=torch.randn(1, 4, TEXT_DIM),
        timestep=torch.tensor([999]),
        return_dict=False,
    )
    with torch.no_grad():
        before = model(**call)[0]  # cond_proj starts at zero: the plain model
        torch.nn.init.normal_(model.transformer.time_embedding.cond_proj.weight)
        after = model(**call)[0]
    assert not torch.allclose(before, after)
    assert model.transformer.time_embedding.cond_proj.in_features == TEXT_DIM


def test_a_pretrained_transformer_takes_no_head():
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="head_channels"):
        GeneratorConfig(pretrained="/nonexistent", head_channels=32)
    with pytest.raises(ConfigError, match="pooled_text"):
        GeneratorConfig(pretrained="/nonexistent", pooled_text=True)


def test_text_standardise_centres_prompts_on_the_training_set_and_saves_its_statistics(tmp_path):
    """Two prompts that differ in one token by d: after standardising, every shared token is zero and that token is
    +-sqrt(7/2) in every channel (+-d/2 over the spread of the 8 centred token states, d/2 sqrt(2/7)), whatever
    d's size; the statistics travel with the weights."""
    cfg = GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=32,
        patch_size=P,
        patch_size_t=PT,
        max_text_tokens=4,
        text_standardise=True,
    )
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 16, 4)
    shared = torch.randn(4, TEXT_DIM)
    prompts = shared.repeat(2, 1, 1)
    prompts[1, 2] += torch.linspace(1, 2, TEXT_DIM)  # the "colour word"
    model.set_text_statistics(prompts)
    seen = []
    inner = model.transformer.forward
    model.transformer.forward = lambda **kw: (seen.append(kw["encoder_hidden_states"]), inner(**kw))[1]
    with torch.no_grad():
        model(
            hidden_states=torch.randn(2, 4, 2 * C, 8, 8),
            encoder_hidden_states=prompts,
            timestep=torch.tensor([9, 9]),
            return_dict=False,
        )
    states = seen[0]
    assert states[:, [0, 1, 3]].abs().max() < 1e-5
    torch.testing.assert_close(states[1, 2], torch.full((TEXT_DIM,), 3.5**0.5))
    torch.testing.assert_close(states[0, 2], -states[1, 2])
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.text_standardise
    torch.testing.assert_close(loaded.text_mean, model.text_mean, rtol=0, atol=0)
    torch.testing.assert_close(loaded.text_scale, model.text_scale, rtol=0, atol=0)
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="text_standardise"):
        GeneratorConfig(pretrained="/nonexistent", text_standardise=True)


def test_the_text_prior_starts_at_zero_learns_each_prompts_clip_and_round_trips(tmp_path):
    """``text_prior``: a rank-r map from the mean token state to a whole latent clip, added to the output. It
    starts as the model without it, and alone (the transformer frozen) it fits a different clip per prompt."""
    cfg = toy_config(head_channels=0, text_prior=4)
    with pytest.raises(ValueError, match="latent length"):
        build_transformer(cfg, C, TEXT_DIM, 32, 32, 16, 4)
    torch.manual_seed(0)
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 16, 4, latent_frames=4)
    plain = toy(pooled_text=False)  # the same seed: the same transformer weights
    plain_state = {
        k.removeprefix("transformer."): v for k, v in model.state_dict().items() if k.startswith("transformer.")
    }
    plain.load_state_dict(plain_state)
    x, text = torch.randn(2, 4, 2 * C, 8, 8), torch.randn(2, 4, TEXT_DIM)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([999, 999]), return_dict=False)
    with torch.no_grad():
        torch.testing.assert_close(model(**call)[0], plain(**call)[0])
    targets = torch.randn(2, 4, C, 8, 8)  # one clip per prompt, beyond what the frozen transformer outputs
    with torch.no_grad():
        base = plain(**call)[0]
    prior = [model.prior_text.weight, model.prior_text.bias, model.prior_basis]
    opt = torch.optim.Adam(prior, lr=3e-2)
    for _ in range(300):
        loss = (model(**call)[0] - base - targets).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 1e-3 * targets.square().mean().item()
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.text_prior == 4 and loaded.config.prior_frames == 4
    with torch.no_grad():
        torch.testing.assert_close(loaded(**call)[0], model.eval()(**call)[0])


def test_the_head_film_starts_as_the_plain_head_and_tells_prompts_and_frames_apart(tmp_path):
    """``head_film``: the conv head's hidden layers scaled and shifted by the pooled prompt and the latent frame's
    index. At the start it is the model without it; with the transformer's output held at zero and one input for
    every prompt and frame, only the FiLM head fits a different target per (prompt, frame) (the head alone cannot
    beat the targets' spread around their mean), and it round-trips."""

    def build(film: bool):
        cfg = toy_config(head_channels=16, head_film=film)
        torch.manual_seed(0)
        return cfg, build_transformer(cfg, C, TEXT_DIM, 32, 32, 16, 4, latent_frames=4)

    with pytest.raises(ValueError, match="head_film"):
        GeneratorConfig(head_film=True)  # no head to condition
    cfg, model = build(True)
    _, plain = build(False)
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if "film" not in k and "head_" not in k})
    g = torch.Generator().manual_seed(3)
    x = torch.randn(1, 1, 2 * C, 8, 8, generator=g).expand(2, 4, -1, -1, -1)  # one input for every prompt and frame
    text = torch.randn(2, 4, TEXT_DIM, generator=g)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([999, 999]), return_dict=False)
    with torch.no_grad():
        torch.testing.assert_close(model(**call)[0], plain(**call)[0])
    targets = torch.randn(2, 4, C, 8, 8, generator=g)
    spread = float((targets - targets.mean(dim=(0, 1), keepdim=True)).square().mean())

    def fitted(m) -> float:
        with torch.no_grad():
            m.transformer.proj_out.weight.zero_()
            m.transformer.proj_out.bias.zero_()
        trained = [p for n, p in m.named_parameters() if not n.startswith("transformer.")]
        opt = torch.optim.Adam(trained, lr=1e-2)
        for _ in range(400):
            loss = (m(**call)[0] - targets).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        return loss.item()

    assert fitted(plain) >= 0.99 * spread
    assert fitted(model) < 0.5 * spread
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.head_film
    with torch.no_grad():
        torch.testing.assert_close(loaded(**call)[0], model.eval()(**call)[0])
