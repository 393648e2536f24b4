"""DVC stage ``keyframes``: exact-budget key frames per episode (RDP on robot states, or Uniform).

dvc.yaml cmd: ``python stages/keyframes.py <prepared_dir> <out_dir> <reports_dir> <metrics_json>``
(params ``keyframe_ratio`` and section ``keyframes``). Writes ``<out_dir>/{train,eval}.h5`` + ``meta.json``,
figures of a few episodes (RDP and Uniform side by side) in ``<reports_dir>``, and a summary metrics file.
"""

import numpy as np

from kw.config import load_section, read_params
from kw.data.prepared_split import PreparedDataset
from kw.errors import run_stage
from kw.io import atomic_path, write_json
from kw.keyframes.config import KeyframesConfig, check_keyframe_ratio
from kw.keyframes.figures import draw_episode, state_labels
from kw.keyframes.select import build_keyframes


def main(argv: list) -> None:
    prepared_dir, out_dir, reports_dir, metrics_path = argv
    cfg = load_section(KeyframesConfig, "keyframes")
    ratio = check_keyframe_ratio(read_params().get("keyframe_ratio"))
    meta = build_keyframes(prepared_dir, out_dir, cfg, ratio)
    mean, std = (np.array(meta["normalisation"][m]) for m in ("mean", "std"))
    with atomic_path(reports_dir, is_dir=True) as tmp:
        for split in meta["splits"]:
            with PreparedDataset(f"{prepared_dir}/{split}.h5") as ds:
                states = (ds.state_vectors(cfg.state_keys, 0, cfg.plot_episodes) - mean) / std  # plotted only
                labels = state_labels(cfg.state_keys, [ds.states(k, 0, 1).shape[2] for k in cfg.state_keys])
                for i in range(min(cfg.plot_episodes, len(ds))):
                    ep = ds[i]
                    draw_episode(tmp, f"{split}_{i}", ep.frames, states[i], labels, meta["k"], ep.instruction)
    write_json(
        metrics_path,
        {
            "k": meta["k"],
            **{
                f"{split}_{key}": value
                for split, s in meta["splits"].items()
                for key, value in s.items()
                if value is not None
            },
        },
    )


if __name__ == "__main__":
    run_stage("keyframes", main)
