"""Every model trains through the same loop and resumes exactly: an interrupted run continued from its checkpoint
ends with the same weights and losses as an uninterrupted one; the model folder round-trips."""

import json
import re

import numpy as np
import pytest
import torch

from kw.gaps.config import GapModelConfig
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.training.config import LoopConfig
from kw.interp.film import FILM, film_loss
from kw.gaps.model import GapEstimator, gap_loss
from kw.generator.model import (
    CachedClips,
    GeneratorLoss,
    build_scheduler,
    build_transformer,
    cache_clips,
    make_pipeline,
)
from kw.generator.vae import build_vae, vae_loss
from kw.training.loop import fit
from kw.training.run import train_and_save
from kw.weights import load_weights

LOOP = LoopConfig(steps=4, batch_size=2, checkpoint_every=2, log_every=1, lr=1e-3)


class Samples(torch.utils.data.Dataset):
    def __init__(self, make, n=4):
        self.items = [make(i) for i in range(n)]

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _img(i, size=16):
    return torch.rand(3, size, size, generator=torch.Generator().manual_seed(i)) * 2 - 1


def gap_case():
    return (
        lambda: GapEstimator(GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8)),
        gap_loss,
        Samples(lambda i: {"first": _img(i), "second": _img(i + 9), "gap": torch.tensor(float(i + 1))}),
    )


def film_case():
    cfg = FilmConfig(
        pyramid_levels=3,
        fusion_pyramid_levels=3,
        specialized_levels=1,
        sub_levels=2,
        filters=4,
        flow_convs=[1, 1],
        flow_filters=[4, 4],
    )
    return (
        lambda: FILM(cfg),
        film_loss,
        Samples(lambda i: {"first": _img(i), "second": _img(i + 1), "middle": _img(i + 2), "t": torch.tensor(0.5)}),
    )


def vae_case():
    cfg = VaeConfig(block_out_channels=[4, 4, 4], norm_num_groups=4)
    return (
        lambda: build_vae(cfg),
        lambda m, b: vae_loss(m, b, 1e-6),
        Samples(lambda i: {"video": torch.stack([_img(i + k) for k in range(9)], dim=1)}),
    )


def generator_case():
    cfg = GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=16,
        max_text_tokens=4,
        patch_size_t=2,
        ofs_embedding=True,
    )
    torch.manual_seed(0)
    vae = build_vae(VaeConfig(block_out_channels=[4, 4, 4], norm_num_groups=4)).eval()
    clips = [np.random.default_rng(i).integers(0, 256, (9, 16, 16, 3), dtype=np.uint8) for i in range(4)]
    data = CachedClips(cache_clips(vae, clips, cfg, 0, patch_size_t=2), torch.randn(2, 4, 6), np.arange(4) % 2)
    make = lambda: build_transformer(cfg, 4, 6, 16, 16, 9, 4)  # noqa: E731
    loss = GeneratorLoss(make_pipeline(vae, make(), build_scheduler(cfg)), cfg, torch.zeros(4, 6), 16, 16)
    return make, loss, data


@pytest.mark.parametrize("case", [gap_case, film_case, vae_case, generator_case])
def test_resume_equals_uninterrupted_for_every_model(case, tmp_path):
    make, loss, data = case()

    def fresh():
        torch.manual_seed(0)
        return make()

    whole_model = fresh()
    whole = fit(whole_model, loss, data, LOOP, tmp_path / "a", "fp")
    part = fresh()
    fit(part, loss, data, LOOP, tmp_path / "b", "fp", stop_after=3)  # killed after step 3: step_2 is on disk
    resumed_model = fresh()
    resumed = fit(resumed_model, loss, data, LOOP, tmp_path / "b", "fp")
    assert resumed.resumed_from == 2 and resumed.losses == whole.losses
    for (name, a), b in zip(whole_model.state_dict().items(), resumed_model.state_dict().values()):
        assert torch.equal(a, b), name


def test_the_live_metrics_of_a_resumed_run_equal_an_uninterrupted_runs(tmp_path):
    make, loss, data = gap_case()
    torch.manual_seed(0)
    fit(make(), loss, data, LOOP, tmp_path / "a", "fp", live_dir=tmp_path / "live_a")
    torch.manual_seed(0)
    fit(make(), loss, data, LOOP, tmp_path / "b", "fp", stop_after=3, live_dir=tmp_path / "live_b")
    killed = (tmp_path / "live_b" / "plots" / "metrics" / "loss.tsv").read_text().splitlines()
    assert len(killed) == 1 + 3  # live while it ran: three steps logged before the "kill"
    torch.manual_seed(0)
    assert fit(make(), loss, data, LOOP, tmp_path / "b", "fp", live_dir=tmp_path / "live_b").resumed_from == 2
    files = sorted(p.relative_to(tmp_path / "live_a") for p in (tmp_path / "live_a").rglob("*") if p.is_file())
    assert [str(f) for f in files] == ["metrics.json", "plots/metrics/loss.tsv", "plots/metrics/lr.tsv"]
    for f in files:
        assert (tmp_path / "live_a" / f).read_bytes() == (tmp_path / "live_b" / f).read_bytes(), f


def test_model_folder_round_trip(tmp_path):
    make, loss, data = gap_case()
    torch.manual_seed(0)
    model = make()
    train_and_save(
        "train_gap",
        model,
        loss,
        data,
        GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8),
        LOOP,
        [],
        tmp_path / "model",
        tmp_path / "ckpt",
        tmp_path / "live",
    )
    meta = json.loads((tmp_path / "model" / "meta.json").read_text())
    assert meta["steps"] == 4 and meta["final_loss"] > 0 and "seconds" not in meta
    run = json.loads((tmp_path / "ckpt" / "run.json").read_text())
    assert run["steps"] == 4 and run["resumed_from"] == 0 and run["seconds"] >= 0
    assert (tmp_path / "model" / "loss.png").is_file()
    # DVCLive: every step's loss and learning rate, the last values in metrics.json
    rows = (tmp_path / "live" / "plots" / "metrics" / "loss.tsv").read_text().splitlines()
    assert rows[0] == "step\tloss" and [r.split("\t")[0] for r in rows[1:]] == ["1", "2", "3", "4"]
    live = json.loads((tmp_path / "live" / "metrics.json").read_text())
    assert live["step"] == 4 and live["lr"] == LOOP.lr and live["loss"] == pytest.approx(meta["final_loss"])
    torch.manual_seed(5)
    again = load_weights(tmp_path / "model", make()).eval()
    model.eval()
    b = {k: torch.stack([data[i][k] for i in range(2)]) for k in data[0]}
    assert torch.equal(model(b["first"], b["second"]), again(b["first"], b["second"]))


def test_a_checkpoint_made_by_other_code_is_not_resumed(tmp_path, monkeypatch):
    import kw.training.run as tr

    make, loss, data = gap_case()
    cfg = GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8)
    args = (loss, data, cfg, LOOP, [], tmp_path / "model", tmp_path / "ckpt", tmp_path / "live")
    torch.manual_seed(0)
    first = train_and_save("train_gap", make(), *args)
    assert first.resumed_from == 0
    assert train_and_save("train_gap", make(), *args).resumed_from == 4  # same code: the finished run is reused
    folder = {f.name: f.read_bytes() for f in (tmp_path / "model").iterdir()}
    recorded = json.loads((tmp_path / "ckpt" / "run.json").read_text())["fingerprint"]
    monkeypatch.setattr(tr, "code_digest", lambda: "edited")
    torch.manual_seed(0)  # make() draws the initial weights: the same ones as the first run's
    assert train_and_save("train_gap", make(), *args).resumed_from == 0
    # retrained from scratch by edited code that computes the same: the model folder is the same bytes (no code
    # digest in it, so `dvc commit` after such an edit records what a fresh clone's run writes)
    assert json.loads((tmp_path / "ckpt" / "run.json").read_text())["fingerprint"] != recorded
    assert {f.name: f.read_bytes() for f in (tmp_path / "model").iterdir()} == folder


def test_only_settings_that_change_the_trajectory_are_in_the_fingerprint():
    from dataclasses import replace

    from kw.training.run import fingerprint

    cfg = GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8)
    base = fingerprint(cfg, LOOP, {})
    for same in (dict(steps=LOOP.steps * 10), dict(log_every=7), dict(checkpoint_every=3), dict(keep_checkpoints=9)):
        assert fingerprint(cfg, replace(LOOP, **same), {}) == base, same
    for other in (dict(lr=LOOP.lr * 2), dict(batch_size=LOOP.batch_size * 2), dict(seed=LOOP.seed + 1)):
        assert fingerprint(cfg, replace(LOOP, **other), {}) != base, other
    assert fingerprint(cfg, LOOP, {"data.h5": "x"}) != base
    # a decaying learning rate reads the run's length: a longer run is another trajectory
    decaying = replace(LOOP, lr_decay_steps=1)
    assert fingerprint(cfg, decaying, {}) != base
    assert fingerprint(cfg, replace(decaying, steps=LOOP.steps * 10), {}) != fingerprint(cfg, decaying, {})
    assert fingerprint(cfg, replace(decaying, log_every=7), {}) == fingerprint(cfg, decaying, {})


def test_epochs_give_the_steps_of_the_dataset(tmp_path):
    from dataclasses import replace

    make, loss, data = gap_case()  # 4 samples
    cfg = GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8)
    by_epochs = replace(LOOP, steps=0, epochs=1.5)  # 1.5 x 4 samples / batch 2 = 3 steps
    assert by_epochs.steps_for(len(data)).steps == 3 and by_epochs.steps_for(5).steps == 4  # ceil(3.75)
    assert LOOP.steps_for(1000).steps == LOOP.steps  # steps as given
    result = train_and_save(
        "train_gap", make(), loss, data, cfg, by_epochs, [], tmp_path / "m", tmp_path / "c", tmp_path / "live"
    )
    meta = json.loads((tmp_path / "m" / "meta.json").read_text())
    assert result.steps == 3 and (meta["steps"], meta["epochs"]) == (3, 1.5)
    # more epochs continue the run (epochs, like steps, are not in the fingerprint)
    again = train_and_save(
        "train_gap",
        make(),
        loss,
        data,
        cfg,
        replace(by_epochs, epochs=2.0),
        [],
        tmp_path / "m",
        tmp_path / "c",
        tmp_path / "live",
    )
    assert again.resumed_from == 3 and again.steps == 4  # from the first run's last checkpoint
    from kw.errors import InputError

    with pytest.raises(InputError, match="loop.epochs=1.5: the training set is empty"):
        by_epochs.steps_for(0)
    assert replace(by_epochs, epochs=0.7, batch_size=1).steps_for(10).steps == 7  # exact, not ceil(7.000000001)


@pytest.mark.parametrize(
    "values, text",
    [
        (dict(steps=10, epochs=2.0), "loop.epochs=2.0: and loop.steps=10 both given"),
        (dict(steps=0, epochs=0.0), "loop.steps=0: with loop.epochs=0: give one of the two > 0"),
        (dict(steps=0, epochs=-1.0), "loop.epochs=-1.0: must be >= 0"),
    ],
)
def test_steps_or_epochs_one_of_the_two(values, text):
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match=re.escape(text)):
        LoopConfig(**values)
