"""FILM checkpoint conversion: synthetic tensors named and shaped as the official TF SavedModel's variables and as
dajes/frame-interpolation-pytorch's state_dict (each built here from its own source code's construction rules, not
from our mapping), converted, loaded strictly; the HWIO -> OIHW transpose checked numerically against TF's conv
semantics; the port built from the TF tensors the way its ``export.py`` does converts to the same weights; strict
errors for extra, missing, duplicate and wrongly shaped tensors; files read and written without pickle."""

import re

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from kw.interp.config import FilmConfig
from kw.tools.convert_film import FILM_NET, convert_file, convert_state, detect_kind, film_net_config
from kw.interp.film import FILM, load_film_weights

SMALL = FilmConfig(**{**FILM_NET, "filters": 2, "flow_filters": [2, 2, 2, 2]})  # film_net's structure, tiny widths
OTHER = FilmConfig(
    pyramid_levels=4,
    fusion_pyramid_levels=3,
    specialized_levels=1,
    sub_levels=2,
    filters=3,
    flow_convs=[1, 2],
    flow_filters=[4, 6],
)


def tf_source(c: FilmConfig, seed: int = 0, suffix: str = ":0") -> dict:
    """``{variable name: HWIO array}`` in creation order, following models/film_net/*.py of google-research."""
    rng, out, k = np.random.default_rng(seed), {}, c.filters

    def conv(name, size, cin, cout):
        out[f"{name}/kernel{suffix}"] = rng.standard_normal((size, size, cin, cout)).astype(np.float32)
        out[f"{name}/bias{suffix}"] = rng.standard_normal(cout).astype(np.float32)

    cin = 3
    for i in range(c.sub_levels):  # SubTreeExtractor
        conv(f"feat_net/sub_extractor/cfeat_conv_{2 * i}", 3, cin, k << i)
        conv(f"feat_net/sub_extractor/cfeat_conv_{2 * i + 1}", 3, k << i, k << i)
        cin = k << i
    ch = [sum(k << j for j in range(c.sub_levels) if j <= i) for i in range(c.pyramid_levels)]  # cascade

    def flow(name, cin, convs, filters):  # FlowEstimator
        for n in range(convs):
            conv(f"{name}/conv_{n}", 3, cin if n == 0 else filters, filters)
        conv(f"{name}/conv_{convs}", 1, filters, filters // 2)
        conv(f"{name}/conv_{convs + 1}", 1, filters // 2, 2)

    for i in range(c.specialized_levels):
        flow(f"predict_flow/flow_predictor_{i}", 2 * ch[i], c.flow_convs[i], c.flow_filters[i])
    flow("predict_flow/flow_predictor_shared", 2 * ch[c.specialized_levels], c.flow_convs[-1], c.flow_filters[-1])
    levels, m = c.fusion_pyramid_levels, c.specialized_levels
    aligned = [2 * (3 + ch[i]) + 4 for i in range(levels)]  # both warped images + features, both flows
    nf = [(k << i) if i < m else (k << m) for i in range(levels - 1)]
    names = iter(["fusion/conv2d"] + [f"fusion/conv2d_{n}" for n in range(1, 3 * levels)])  # Keras' unique names
    for i in range(levels - 1):
        conv(next(names), 2, aligned[-1] if i == levels - 2 else nf[i + 1], nf[i])
        conv(next(names), 3, aligned[i] + nf[i], nf[i])
        conv(next(names), 3, nf[i], nf[i])
    conv(next(names), 1, nf[0], 3)
    return out


def port_shapes(c: FilmConfig) -> dict:
    """``{state_dict key: OIHW shape}`` in module order, following dajes/frame-interpolation-pytorch's modules."""
    out, k = {}, c.filters

    def conv(name, size, cin, cout):
        out[f"{name}.weight"], out[f"{name}.bias"] = (cout, cin, size, size), (cout,)

    cin = 3
    for i in range(c.sub_levels):
        conv(f"extract.extract_sublevels.convs.{i}.0.0", 3, cin, k << i)
        conv(f"extract.extract_sublevels.convs.{i}.1.0", 3, k << i, k << i)
        cin = k << i
    cin, ests = k << 1, []
    for i in range(len(c.flow_convs)):
        ests.append((cin, c.flow_convs[i], c.flow_filters[i]))
        cin += k << (i + 2)
    for prefix, (cin, convs, filters) in [("predict_flow._predictor", ests[-1])] + [
        (f"predict_flow._predictors.{r}", e) for r, e in enumerate(ests[:-1][::-1])
    ]:
        for n in range(convs):
            conv(f"{prefix}._convs.{n}.0", 3, cin if n == 0 else filters, filters)
        conv(f"{prefix}._convs.{convs}.0", 1, filters, filters // 2)
        conv(f"{prefix}._convs.{convs + 1}.0", 1, filters // 2, 2)
    at_level = lambda level: (sum(k << i for i in range(level)) + 3 + 2) * 2  # noqa: E731
    conv("fuse.output_conv", 1, k, 3)
    cin, increase = at_level(c.sub_levels), 0
    for n, i in enumerate(reversed(range(c.sub_levels))):
        nf = (k << i) if i < c.specialized_levels else (k << c.specialized_levels)
        conv(f"fuse.convs.{n}.0.0", 2, cin, nf)
        conv(f"fuse.convs.{n}.1.0", 3, cin + (increase or nf), nf)
        conv(f"fuse.convs.{n}.2.0", 3, nf, nf)
        cin, increase = nf, at_level(i) - nf // 2
    return out


def port_from_tf(tf: dict) -> dict:
    """The port's state_dict made from TF variables as its export.py does (zip in its sorted orders, permute)."""
    parts = {
        p: {n[len(p) + 1 :]: v for n, v in tf.items() if n.startswith(p + "/")}
        for p in ("feat_net", "predict_flow", "fusion")
    }
    flow = sorted(parts["predict_flow"].items(), key=lambda x: x[0].split("/")[0], reverse=True)
    fuse = sorted(
        parts["fusion"].items(), reverse=True, key=lambda x: int((x[0].split("/")[0].split("_")[1:] or [0])[0]) // 3
    )
    shapes, out = port_shapes(SMALL), {}
    for prefix, items in (("extract.", list(parts["feat_net"].items())), ("predict_flow.", flow), ("fuse.", fuse)):
        keys = [n for n in shapes if n.startswith(prefix)]
        assert len(keys) == len(items)
        for key, (name, value) in zip(keys, items):
            out[key] = torch.from_numpy(value).permute(3, 2, 0, 1) if "kernel" in name else torch.from_numpy(value)
            assert tuple(out[key].shape) == shapes[key], (key, name)
    return out


def _loads(state: dict, cfg: FilmConfig) -> FILM:
    model = FILM(cfg)
    model.load_state_dict(state, strict=True)
    return model


def _tf_conv_same(x: np.ndarray, kernel: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """TF Conv2D(padding='same') on ``x (H, W, C)``: ``(k - 1) // 2`` zeros before, the rest after."""
    size = kernel.shape[0]
    before = (size - 1) // 2
    xp = np.pad(x, ((before, size - 1 - before), (before, size - 1 - before), (0, 0)))
    h, w = x.shape[:2]
    out = sum(
        np.einsum("hwi,io->hwo", xp[dy : dy + h, dx : dx + w], kernel[dy, dx])
        for dy in range(size)
        for dx in range(size)
    )
    return out + bias


@pytest.mark.parametrize("cfg", [SMALL, OTHER], ids=["film_net-structure", "other-structure"])
def test_tf_converts_strictly_and_lands_transposed(cfg):
    tf = tf_source(cfg)
    state = convert_state(tf, "tf", cfg)
    model = _loads(state, cfg)
    kernel = tf["predict_flow/flow_predictor_shared/conv_1/kernel:0"]
    assert torch.equal(state["flow.shared.net.1.0.weight"], torch.from_numpy(kernel.transpose(3, 2, 0, 1)))
    last = 3 * (cfg.fusion_pyramid_levels - 1)
    assert torch.equal(state["fusion.out.bias"], torch.from_numpy(tf[f"fusion/conv2d_{last}/bias:0"]))
    for ours, name in [
        (model.features.subtree.blocks[0][0], "feat_net/sub_extractor/cfeat_conv_0"),
        (model.fusion.up[0], "fusion/conv2d"),
    ]:  # a 3x3 and a 2x2 ("same": pad bottom/right)
        cin = tf[f"{name}/kernel:0"].shape[2]
        x = np.random.default_rng(2).standard_normal((6, 5, cin)).astype(np.float32)
        want = _tf_conv_same(x, tf[f"{name}/kernel:0"], tf[f"{name}/bias:0"])
        with torch.no_grad():
            got = ours(torch.from_numpy(x).permute(2, 0, 1)[None])[0].permute(1, 2, 0).numpy()
        if name.startswith("feat_net"):
            want = np.where(want > 0, want, 0.2 * want)  # FILM's leaky ReLU
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_port_converts_and_agrees_with_tf_through_its_export_logic():
    tf = tf_source(SMALL, suffix=":0")
    port = port_from_tf(tf)
    assert detect_kind(tf) == "tf" and detect_kind(port) == "port"
    state = convert_state(port, "port", SMALL)
    _loads(state, SMALL)
    assert torch.equal(state["fusion.up.3.1.weight"], port["fuse.convs.0.0.0.weight"])  # coarse-first in the port
    assert torch.equal(state["flow.specialised.2.net.0.0.weight"], port["predict_flow._predictors.0._convs.0.0.weight"])
    from_tf = convert_state({k.removesuffix(":0"): v for k, v in tf.items()}, "tf", SMALL)  # ':0' is optional
    assert state.keys() == from_tf.keys() and all(torch.equal(state[k], from_tf[k]) for k in state)


def test_full_film_net_layout_maps_and_keras_numbering_may_be_offset():
    cfg = film_net_config()

    def renumber(name: str) -> str:  # conv2d_7, ... as a later model's
        return re.sub(r"^fusion/conv2d(?:_(\d+))?/", lambda m: f"fusion/conv2d_{int(m.group(1) or 0) + 7}/", name)

    state = convert_state({renumber(n): v for n, v in tf_source(cfg).items()}, "tf", cfg)
    assert sum(v.numel() for v in state.values()) == 34_436_667
    _loads(state, cfg)


def test_strict_errors():
    tf = tf_source(SMALL)
    extra = {**tf, "fusion/conv2d_13/kernel:0": np.zeros((1, 1, 2, 3), np.float32)}
    with pytest.raises(ValueError, match=r"unused source tensor 'fusion/conv2d_13/kernel:0'.*lacks"):
        convert_state(extra, "tf", SMALL)
    with pytest.raises(ValueError, match=r"unused source tensor 'optimizer/iter'"):
        convert_state({**tf, "optimizer/iter": np.zeros(())}, "tf", SMALL)
    missing = {k: v for k, v in tf.items() if k != "predict_flow/flow_predictor_1/conv_2/bias:0"}
    with pytest.raises(ValueError, match=r"unfilled parameter flow\.specialised\.1\.net\.2\.0\.bias"):
        convert_state(missing, "tf", SMALL)
    wrong = {**tf, "fusion/conv2d_4/kernel:0": tf["fusion/conv2d_4/kernel:0"][:, :, :-1]}
    with pytest.raises(ValueError, match=r"shape mismatch: 'fusion/conv2d_4/kernel:0'.*fusion\.convs\.1\.0\.0"):
        convert_state(wrong, "tf", SMALL)
    with pytest.raises(ValueError, match=r"not a 4-D HWIO kernel"):
        convert_state({**tf, "fusion/conv2d/kernel:0": np.zeros((2, 2, 4), np.float32)}, "tf", SMALL)
    with pytest.raises(ValueError, match=r"both map to features\.subtree\.blocks\.0\.0\.0\.bias"):
        convert_state({**tf, "feat_net/sub_extractor/cfeat_conv_0/bias": np.zeros(2, np.float32)}, "tf", SMALL)
    port = port_from_tf(tf)
    bad = {**port, "fuse.output_conv.weight": torch.zeros(3, 2, 2, 2)}
    with pytest.raises(ValueError, match=r"shape mismatch: 'fuse\.output_conv\.weight'"):
        convert_state(bad, "port", SMALL)
    with pytest.raises(ValueError, match=r"unused source tensor 'fuse\.convs\.4\.0\.0\.weight'.*lacks"):
        convert_state({**port, "fuse.convs.4.0.0.weight": torch.zeros(2, 2, 2, 2)}, "port", SMALL)
    with pytest.raises(ValueError, match=r"unfilled parameter fusion\.out\.bias"):
        convert_state({k: v for k, v in port.items() if k != "fuse.output_conv.bias"}, "port", SMALL)
    with pytest.raises(ValueError, match=r"unused source tensor 'extract"):  # TF names are not the port's
        convert_state(port, "tf", SMALL)
    with pytest.raises(ValueError, match=r"unused source tensor"):  # a structure that is not film_net's
        convert_state(tf, "tf", OTHER)
    with pytest.raises(ValueError, match=r"kind="):
        convert_state(tf, "keras", SMALL)


def test_convert_file_npz_and_safetensors_roundtrip(tmp_path):
    tf = tf_source(SMALL)
    np.savez(tmp_path / "film_tf.npz", **tf)
    dest = convert_file(tmp_path / "film_tf.npz", tmp_path / "out" / "film.safetensors", None, SMALL)
    state = load_file(str(dest))
    assert torch.equal(
        state["features.subtree.blocks.1.0.0.weight"],
        torch.from_numpy(tf["feat_net/sub_extractor/cfeat_conv_2/kernel:0"]).permute(3, 2, 0, 1),
    )
    load_film_weights(FILM(SMALL), str(dest))  # the loader the pipeline uses (strict, safetensors only)
    assert sorted(p.name for p in dest.parent.iterdir()) == ["film.safetensors"]  # no temporary sibling left
    save_file({k: v.half().contiguous() for k, v in port_from_tf(tf).items()}, str(tmp_path / "port.safetensors"))
    port_state = load_file(
        str(convert_file(tmp_path / "port.safetensors", tmp_path / "port_out.safetensors", "port", SMALL))
    )
    assert all(v.dtype == torch.float32 for v in port_state.values())
    assert torch.allclose(port_state["fusion.out.weight"], state["fusion.out.weight"], atol=1e-2)


def test_convert_file_refuses_pickles_and_writes_nothing_on_error(tmp_path):
    (tmp_path / "film_net_fp32.pt").write_bytes(b"PK\x03\x04")
    with pytest.raises(ValueError, match=r"not opened here"):
        convert_file(tmp_path / "film_net_fp32.pt", tmp_path / "x.safetensors")
    tf = tf_source(SMALL)
    np.savez(tmp_path / "bad.npz", **{k: v for k, v in tf.items() if "conv2d_5/" not in k})
    with pytest.raises(ValueError, match=r"unfilled parameter fusion\.convs\.1\.1\.0"):
        convert_file(tmp_path / "bad.npz", tmp_path / "y.safetensors", "tf", SMALL)
    with pytest.raises(ValueError, match=r"not found"):
        convert_file(tmp_path / "absent.npz", tmp_path / "z.safetensors")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz", "film_net_fp32.pt"]
