"""The shared training loop: deterministic batches, loss goes down, resume equals an uninterrupted run, and no
checkpoint is ever deleted because a setting changed."""

import dataclasses
import json

import numpy as np
import torch
from hypothesis import given, settings, strategies as st

from kw.training.batches import batch_indices
from kw.training.loop import LoopConfig, fit


@given(size=st.integers(1, 30), batch=st.integers(1, 40), seed=st.integers(0, 5))
@settings(max_examples=60, deadline=None)
def test_batches_walk_through_epoch_permutations(size, batch, seed):
    stream = np.concatenate([batch_indices(s, size, batch, seed) for s in range(1, 4)])
    epochs = len(stream) // size
    for e in range(epochs):  # every full epoch is a permutation of the dataset
        assert sorted(stream[e * size : (e + 1) * size]) == list(range(size))
    assert np.array_equal(batch_indices(2, size, batch, seed), stream[batch : 2 * batch])


class Toy(torch.utils.data.Dataset):
    def __init__(self):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(32, 4, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5, 3.0]) + 0.1

    def __len__(self):
        return 32

    def __getitem__(self, i):
        return {"x": self.x[i], "y": self.y[i]}


def _model():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Dropout(0.1), torch.nn.Linear(8, 1))


def _loss(model, batch):
    return torch.nn.functional.mse_loss(model(batch["x"]).squeeze(1), batch["y"])


CFG = LoopConfig(steps=40, batch_size=8, grad_accum=2, lr=3e-2, checkpoint_every=10, log_every=5)


def test_loss_decreases(tmp_path):
    result = fit(_model(), _loss, Toy(), CFG, tmp_path / "ckpt", "fp")
    assert result.steps == 40 and result.resumed_from == 0
    assert result.losses[-1]["loss"] < 0.2 * result.losses[0]["loss"]


def test_a_diverged_loss_ends_training_in_one_line_naming_the_step(tmp_path):
    import pytest

    from kw.errors import InputError

    def diverging(model, batch):  # finite for 12 steps, then NaN
        diverging.calls += 1
        return _loss(model, batch) * (float("nan") if diverging.calls > 24 else 1.0)  # 2 micro-batches a step

    diverging.calls = 0
    with pytest.raises(InputError, match=r"the loss is nan at step 13: training diverged"):
        fit(_model(), diverging, Toy(), CFG, tmp_path / "ckpt", "fp")
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["step_10"]  # the checkpoint before it is kept


def test_resume_after_interruption_matches_an_uninterrupted_run(tmp_path):
    whole_model = _model()
    whole = fit(whole_model, _loss, Toy(), CFG, tmp_path / "a", "fp")
    part_model = _model()
    first = fit(part_model, _loss, Toy(), CFG, tmp_path / "b", "fp", stop_after=23)  # "killed" after step 23
    assert first.steps == 23 and sorted(p.name for p in (tmp_path / "b").iterdir()) == ["step_10", "step_20"]
    resumed_model = _model()  # a new process: fresh weights, restored from step_20
    resumed = fit(resumed_model, _loss, Toy(), CFG, tmp_path / "b", "fp")
    assert resumed.resumed_from == 20
    assert resumed.losses == whole.losses
    for a, b in zip(whole_model.state_dict().values(), resumed_model.state_dict().values()):
        assert torch.equal(a, b)


def test_the_moving_average_is_what_is_written_and_resumes_exactly(tmp_path):
    """``ema_decay``: the model ends as the average (not the last iterate), and a run killed after step 23 and
    resumed from step_20 (its ``ema.safetensors``) ends with the same average, bit for bit."""
    raw_model, whole_model, resumed_model = _model(), _model(), _model()
    raw = fit(raw_model, _loss, Toy(), CFG, tmp_path / "raw", "fp")
    whole = fit(whole_model, _loss, Toy(), CFG, tmp_path / "a", "fp", ema_decay=0.9)
    assert whole.losses == raw.losses  # the same optimisation; only what is written differs
    assert (tmp_path / "a" / "step_40" / "ema.safetensors").is_file()
    assert "ema.safetensors" in json.loads((tmp_path / "a" / "step_40" / "loop.json").read_text())["files"]
    assert not all(torch.equal(a, b) for a, b in zip(raw_model.parameters(), whole_model.parameters()))
    fit(_model(), _loss, Toy(), CFG, tmp_path / "b", "fp", stop_after=23, ema_decay=0.9)
    resumed = fit(resumed_model, _loss, Toy(), CFG, tmp_path / "b", "fp", ema_decay=0.9)
    assert resumed.resumed_from == 20
    for a, b in zip(whole_model.state_dict().values(), resumed_model.state_dict().values()):
        assert torch.equal(a, b)
    batch = {"x": Toy().x, "y": Toy().y}
    with torch.no_grad():
        assert float(_loss(whole_model.eval(), batch)) < 0.5 * float(_loss(_model().eval(), batch))


def test_the_learning_rate_is_constant_then_a_cosine_tail_to_its_floor():
    cfg = LoopConfig(steps=10, lr=1.0, lr_decay_steps=4, lr_decay_to=0.1)
    rates = [cfg.lr_at(s) for s in range(1, 11)]
    assert rates[:6] == [1.0] * 6  # steps 1..6 at the full rate
    assert np.allclose(rates[6:], [0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * k / 4)) for k in (1, 2, 3, 4)])
    assert rates[-1] == 0.1 and rates[7] == 0.55  # the floor at the last step; halfway down at mid-tail
    assert [LoopConfig(steps=10, lr=2.0).lr_at(s) for s in (1, 10)] == [2.0, 2.0]  # no decay: constant


def test_a_decaying_run_records_its_rates_and_resumes_exactly(tmp_path):
    decaying = dataclasses.replace(CFG, lr_decay_steps=20, lr_decay_to=0.0)
    whole_model = _model()
    whole = fit(whole_model, _loss, Toy(), decaying, tmp_path / "a", "fp")
    logged = {r["step"]: r["lr"] for r in whole.losses}
    assert logged[5] == logged[20] == CFG.lr and 0 < logged[30] < CFG.lr and logged[40] == 0.0
    fit(_model(), _loss, Toy(), decaying, tmp_path / "b", "fp", stop_after=33)
    resumed_model = _model()
    resumed = fit(resumed_model, _loss, Toy(), decaying, tmp_path / "b", "fp")
    assert resumed.resumed_from == 30 and resumed.losses == whole.losses
    for a, b in zip(whole_model.state_dict().values(), resumed_model.state_dict().values()):
        assert torch.equal(a, b)


def test_a_decay_longer_than_the_run_is_refused():
    import pytest

    from kw.errors import InputError

    with pytest.raises(InputError, match="loop.lr_decay_steps"):
        LoopConfig(steps=10, lr_decay_steps=11)
    with pytest.raises(InputError, match="loop.lr_decay_steps=11: more than the 10 steps"):
        LoopConfig(steps=0, epochs=1.0, batch_size=1, lr_decay_steps=11).steps_for(10)


def test_a_checkpoint_of_another_config_is_not_resumed(tmp_path):
    fit(_model(), _loss, Toy(), CFG, tmp_path / "c", "old", stop_after=10)
    again = fit(_model(), _loss, Toy(), CFG, tmp_path / "c", "new")
    assert again.resumed_from == 0
    assert (tmp_path / "c" / "stale-old" / "step_10" / "loop.json").is_file()  # moved aside, not deleted
    assert json.loads((tmp_path / "c" / "stale-old" / "step_10" / "loop.json").read_text())["fingerprint"] == "old"


def test_raising_steps_continues_a_finished_run_as_if_it_had_been_longer(tmp_path):
    longer = dataclasses.replace(CFG, steps=60)
    whole_model = _model()
    whole = fit(whole_model, _loss, Toy(), longer, tmp_path / "a", "fp")
    fit(_model(), _loss, Toy(), CFG, tmp_path / "b", "fp")  # 40 steps, finished
    continued_model = _model()
    continued = fit(continued_model, _loss, Toy(), longer, tmp_path / "b", "fp")
    assert continued.resumed_from == 40 and continued.steps == 60
    assert continued.losses == whole.losses  # the log has the new run's cadence: no row for the old last step
    for a, b in zip(whole_model.state_dict().values(), continued_model.state_dict().values()):
        assert torch.equal(a, b)


def test_fewer_steps_never_resume_past_the_end_and_keep_the_later_checkpoints(tmp_path):
    fit(_model(), _loss, Toy(), CFG, tmp_path / "c", "fp")  # keeps step_30 and step_40
    shorter = fit(_model(), _loss, Toy(), dataclasses.replace(CFG, steps=35), tmp_path / "c", "fp")
    assert shorter.resumed_from == 30 and shorter.steps == 35
    assert (tmp_path / "c" / "step_40").is_dir()


def test_the_log_cadence_is_a_view_of_every_step(tmp_path):
    coarse = fit(_model(), _loss, Toy(), dataclasses.replace(CFG, log_every=20), tmp_path / "d", "fp")
    assert [r["step"] for r in coarse.losses] == [20, 40]
    fine = fit(_model(), _loss, Toy(), dataclasses.replace(CFG, log_every=5), tmp_path / "d", "fp")
    assert fine.resumed_from == 40 and [r["step"] for r in fine.losses] == list(range(5, 41, 5))


def test_a_damaged_checkpoint_falls_back_to_the_one_before_with_a_warning(tmp_path, caplog):
    whole_model = _model()
    whole = fit(whole_model, _loss, Toy(), CFG, tmp_path / "a", "fp")
    fit(_model(), _loss, Toy(), CFG, tmp_path / "b", "fp", stop_after=33)  # keeps step_20 and step_30
    optimizer = tmp_path / "b" / "step_30" / "state" / "optimizer.bin"
    optimizer.write_bytes(optimizer.read_bytes()[: optimizer.stat().st_size // 2])  # cut in half
    resumed_model = _model()
    with caplog.at_level("WARNING"):
        resumed = fit(resumed_model, _loss, Toy(), CFG, tmp_path / "b", "fp")
    assert resumed.resumed_from == 20 and resumed.losses == whole.losses
    for a, b in zip(whole_model.state_dict().values(), resumed_model.state_dict().values()):
        assert torch.equal(a, b)
    assert (
        "step_30 is damaged (state/optimizer.bin has" in caplog.text and "trying the checkpoint before" in caplog.text
    )


def test_an_unreadable_loop_record_is_not_resumed(tmp_path, caplog):
    fit(_model(), _loss, Toy(), CFG, tmp_path / "b", "fp", stop_after=23)
    (tmp_path / "b" / "step_20" / "loop.json").write_text('{"step": 20, "loss')
    with caplog.at_level("WARNING"):
        resumed = fit(_model(), _loss, Toy(), CFG, tmp_path / "b", "fp")
    assert resumed.resumed_from == 10 and "step_20: loop.json is unreadable" in caplog.text
