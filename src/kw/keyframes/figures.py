"""Figures of what the keyframes stage chose (like the paper's appendix D): RDP and Uniform side by side.

Per drawn episode: ``<split>_<i>_trajectory.png`` (each normalised state dimension over the 81 frames, key frames
marked, RDP above Uniform) and ``<split>_<i>_frames.png`` (contact sheet: RDP key frames on the first row,
Uniform on the second, upright images, frame index printed on each).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kw.keyframes.rdp import select_rdp, select_uniform  # noqa: E402
from kw.visual.sheets import contact_sheet  # noqa: E402

_PNG_META = {"Software": None}  # no version string: same figure, same bytes


def plot_trajectory(
    path: Path, states: np.ndarray, labels, rdp_idx: np.ndarray, uni_idx: np.ndarray, title: str
) -> None:
    """``states (F, D)`` normalised; ``labels`` D names."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, idx, name in ((axes[0], rdp_idx, "RDP"), (axes[1], uni_idx, "Uniform")):
        for d in range(states.shape[1]):
            ax.plot(states[:, d], lw=1.2, label=labels[d])
        for i in idx:
            ax.axvline(i, color="k", lw=0.6, alpha=0.5)
        ax.plot(idx, states[idx], "k.", ms=5)
        ax.set_ylabel(f"{name}\n(z-score)")
    axes[0].legend(fontsize=7, ncol=min(len(labels), 5), loc="upper right")
    axes[0].set_title(title, fontsize=9)
    axes[1].set_xlabel("frame")
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata=_PNG_META)
    plt.close(fig)


def draw_episode(
    out_dir: Path, stem: str, frames: np.ndarray, states: np.ndarray, labels, k: int, instruction: str
) -> None:
    """Both figures for one episode; ``states (F, D)`` already normalised."""
    rdp_idx = select_rdp(states[None], k).indices[0]
    uni_idx = select_uniform(1, len(states), k).indices[0]
    plot_trajectory(out_dir / f"{stem}_trajectory.png", states, labels, rdp_idx, uni_idx, f"{instruction} (K={k})")
    cv2.imwrite(str(out_dir / f"{stem}_frames.png"), contact_sheet(frames, [rdp_idx, uni_idx]))


def state_labels(keys, widths) -> list:
    return [f"{k}[{j}]" for k, w in zip(keys, widths) for j in range(w)]
