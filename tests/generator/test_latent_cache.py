"""The generator's latent cache on disk (full) gives what the in-memory one (tiny) gives, streaming, keyed, atomic."""

import pickle  # noqa: S403  (round-trips our own object in a test, the way data-loader workers receive it)

import numpy as np
import pytest
import torch

from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.latent_cache import FIELDS, LatentFile, cache_key, disk_cache
from kw.generator.model import CachedClips, cache_clips, encode_clip_batches
from kw.generator.vae import build_vae
from kw.training.samples import KeyframeClips

CFG = GeneratorConfig(
    patch_size_t=2,
    ofs_embedding=True,
    num_attention_heads=2,
    attention_head_dim=16,
    num_layers=1,
    time_embed_dim=16,
    max_text_tokens=8,
)


@pytest.fixture(scope="module")
def vae():
    torch.manual_seed(0)
    return build_vae(VaeConfig(block_out_channels=[4, 8, 8], norm_num_groups=4)).eval()


def _clips(n=5, frames=9):
    return [np.random.default_rng(i).integers(0, 256, (frames, 16, 16, 3), dtype=np.uint8) for i in range(n)]


def test_disk_cache_equals_memory_cache_whatever_the_batching(vae, tmp_path):
    clips = _clips()
    memory = cache_clips(vae, clips, CFG, seed=3, batch=4, patch_size_t=2)
    batches = encode_clip_batches(vae, clips, CFG, seed=3, batch=2, patch_size_t=2)
    disk = disk_cache(tmp_path, "k1", batches, len(clips))
    assert isinstance(disk, LatentFile) and disk.rows() == 5
    for name in FIELDS:
        assert memory[name].shape == (5, 4, 4, 4, 4)  # (N, T' padded to 4, C, h, w)
        for i in range(5):
            assert torch.allclose(disk[name][i], memory[name][i], atol=1e-6), (name, i)
    prompts = torch.randn(2, 8, 6)
    a, b = (
        CachedClips(memory, prompts, np.arange(5) % 2),
        CachedClips(pickle.loads(pickle.dumps(disk)), prompts, np.arange(5) % 2),
    )
    for k, v in a[3].items():
        assert torch.allclose(v, b[3][k], atol=1e-6), k


def test_a_cache_is_reused_by_key_and_replaced_when_the_key_changes(vae, tmp_path):
    def never():
        raise AssertionError("re-encoded")
        yield  # pragma: no cover

    clips = _clips(3)
    disk_cache(tmp_path, "k1", encode_clip_batches(vae, clips, CFG, 0, patch_size_t=2), 3)
    assert disk_cache(tmp_path, "k1", never(), 3).rows() == 3
    disk_cache(tmp_path, "k2", encode_clip_batches(vae, clips[:2], CFG, 0, patch_size_t=2), 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latents-k2.h5"]
    assert cache_key({"a": 1, "b": [2]}) == cache_key({"b": [2], "a": 1}) != cache_key({"a": 2, "b": [2]})


def test_an_interrupted_encoding_leaves_no_cache(vae, tmp_path):
    def dies_after_one():
        batches = encode_clip_batches(vae, _clips(4), CFG, 0, batch=2, patch_size_t=2)
        yield next(batches)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        disk_cache(tmp_path, "k", dies_after_one(), 4)
    assert list(tmp_path.iterdir()) == []


def test_keyframe_clips_stream_from_the_prepared_split(keyframed):
    from kw.data.prepared_split import PreparedDataset
    from kw.keyframes.selection import read_keyframes

    clips = KeyframeClips(keyframed["prepared"] / "train.h5", keyframed["keyframes"] / "train.h5", cache_bytes=1)
    indices = read_keyframes(keyframed["keyframes"] / "train.h5").indices
    with PreparedDataset(keyframed["prepared"] / "train.h5") as ds:
        assert len(clips) == len(ds)
        for i in (0, len(ds) - 1):
            assert np.array_equal(clips[i], ds[i].frames[indices[i]])
    assert len(clips.reader._cache) <= 2  # a couple of episodes, not the split


def test_training_on_the_disk_cache_equals_training_in_memory(vae, tmp_path):
    from kw.generator.model import GeneratorLoss, build_scheduler, build_transformer, make_pipeline
    from kw.training.config import LoopConfig
    from kw.training.loop import fit

    clips, prompts, index = _clips(4), torch.randn(2, 8, 6), np.arange(4) % 2
    stores = {
        "memory": cache_clips(vae, clips, CFG, 0, patch_size_t=2),
        "disk": disk_cache(tmp_path / "ck", "k", encode_clip_batches(vae, clips, CFG, 0, patch_size_t=2), 4),
    }
    losses = {}
    for name, store in stores.items():
        torch.manual_seed(0)
        transformer = build_transformer(CFG, 4, 6, 16, 16, 9, 4)
        loss = GeneratorLoss(make_pipeline(vae, transformer, build_scheduler(CFG)), CFG, torch.zeros(8, 6), 16, 16)
        result = fit(
            transformer,
            loss,
            CachedClips(store, prompts, index),
            LoopConfig(steps=3, batch_size=2, checkpoint_every=0, log_every=1, lr=1e-3),
            tmp_path / name,
            "fp",
        )
        losses[name] = [r["loss"] for r in result.losses]
    assert len(losses["disk"]) == 3
    assert np.allclose(losses["disk"], losses["memory"], rtol=1e-5)
