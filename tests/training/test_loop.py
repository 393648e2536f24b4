"""The shared training loop: deterministic batches, loss goes down, resume equals an uninterrupted run."""

import numpy as np
import torch
from hypothesis import given, settings, strategies as st

from kw.training.loop import LoopConfig, batch_indices, fit


@given(size=st.integers(1, 30), batch=st.integers(1, 40), seed=st.integers(0, 5))
@settings(max_examples=60, deadline=None)
def test_batches_walk_through_epoch_permutations(size, batch, seed):
    stream = np.concatenate([batch_indices(s, size, batch, seed) for s in range(1, 4)])
    epochs = len(stream) // size
    for e in range(epochs):  # every full epoch is a permutation of the dataset
        assert sorted(stream[e * size:(e + 1) * size]) == list(range(size))
    assert np.array_equal(batch_indices(2, size, batch, seed), stream[batch:2 * batch])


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


def test_a_checkpoint_of_another_config_is_not_resumed(tmp_path):
    fit(_model(), _loss, Toy(), CFG, tmp_path / "c", "old", stop_after=10)
    again = fit(_model(), _loss, Toy(), CFG, tmp_path / "c", "new")
    assert again.resumed_from == 0
