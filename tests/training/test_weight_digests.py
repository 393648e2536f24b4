"""kw.training.weight_digests: pretrained weights are hashed once per change, and the digest is file_digest's."""

import json
import os

import kw.training.weight_digests as wd
from kw.gaps.config import GapModelConfig
from kw.io import file_digest
from kw.training.run import train_and_save
from kw.training.weight_digests import RECORD, WeightDigests, signature
from test_run import LOOP, gap_case


def _counting(monkeypatch) -> list:
    calls = []

    def counted(path):
        calls.append(path)
        return file_digest(path)

    monkeypatch.setattr(wd, "file_digest", counted)
    return calls


def _weights(tmp_path):
    folder = tmp_path / "CogVideoX" / "transformer"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text("{}")
    (folder / "diffusion_pytorch_model.safetensors").write_bytes(b"weights v1")
    single = tmp_path / "resnet50.safetensors"
    single.write_bytes(b"resnet")
    return folder.parent, single


def test_a_digest_is_computed_once_and_reused_while_the_files_are_unchanged(tmp_path, monkeypatch):
    calls = _counting(monkeypatch)
    folder, single = _weights(tmp_path)
    digests = WeightDigests(tmp_path / "ckpt")
    assert digests[folder] == file_digest(folder) and digests[single] == file_digest(single)
    digests.save()
    record = json.loads((tmp_path / "ckpt" / RECORD).read_text())
    assert record[str(folder.resolve())]["signature"] == signature(folder.resolve())
    assert [e[0] for e in record[str(folder.resolve())]["signature"]] == [
        "transformer/config.json",
        "transformer/diffusion_pytorch_model.safetensors",
    ]
    assert len(calls) == 2
    again = WeightDigests(tmp_path / "ckpt")  # the next start of the stage
    assert again[folder] == file_digest(folder) and again[single] == file_digest(single)
    assert len(calls) == 2 and not again.changed


def test_weights_replaced_in_place_are_hashed_again(tmp_path, monkeypatch):
    calls = _counting(monkeypatch)
    folder, _ = _weights(tmp_path)
    digests = WeightDigests(tmp_path / "ckpt")
    before = digests[folder]
    digests.save()
    shard = folder / "transformer" / "diffusion_pytorch_model.safetensors"
    shard.write_bytes(b"weights v2")  # same size, new content and time
    stat = shard.stat()
    os.utime(shard, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    after = WeightDigests(tmp_path / "ckpt")[folder]
    assert after != before and after == file_digest(folder) and len(calls) == 2
    (folder / "transformer" / "extra.json").write_text("{}")  # a file added
    assert WeightDigests(tmp_path / "ckpt")[folder] == file_digest(folder) and len(calls) == 3


def test_an_unreadable_record_is_only_a_cache(tmp_path, monkeypatch, caplog):
    calls = _counting(monkeypatch)
    _, single = _weights(tmp_path)
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / RECORD).write_text('{"cut sho')
    digests = WeightDigests(tmp_path / "ckpt")
    assert digests[single] == file_digest(single) and len(calls) == 1
    assert "unreadable" in caplog.text
    digests.save()
    assert str(single.resolve()) in json.loads((tmp_path / "ckpt" / RECORD).read_text())


def test_training_hashes_its_pretrained_weights_once_across_restarts(tmp_path, monkeypatch):
    calls = _counting(monkeypatch)
    resnet = tmp_path / "resnet-50"  # a weights folder, as train_gap.model.weights names one
    resnet.mkdir()
    (resnet / "config.json").write_text("{}")
    single = resnet / "model.safetensors"
    single.write_bytes(b"resnet")
    make, loss, data = gap_case()
    cfg = GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8, weights=str(resnet))
    args = (loss, data, cfg, LOOP, [], tmp_path / "model", tmp_path / "ckpt", tmp_path / "live")
    assert train_and_save("train_gap", make(), *args).resumed_from == 0
    meta = json.loads((tmp_path / "model" / "meta.json").read_text())
    assert meta["data"] == {f"weights:{resnet}": file_digest(resnet)}
    assert train_and_save("train_gap", make(), *args).resumed_from == LOOP.steps  # resumed, not hashed again
    assert len(calls) == 1
    single.write_bytes(b"other resnet")  # replaced in place: a different fingerprint, so it starts over
    stat = single.stat()
    os.utime(single, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert train_and_save("train_gap", make(), *args).resumed_from == 0
    assert len(calls) == 2
