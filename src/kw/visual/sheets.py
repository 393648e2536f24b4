"""Contact sheets: rows of labelled frames in one image, for a person to look at (simulate's task sheets, the
key-frame figures, the paper's frame strips). Frames are uint8 RGB ``(F, H, W, 3)``, upright; sheets are BGR for
``cv2.imwrite``.
"""

from __future__ import annotations

import cv2
import numpy as np


def contact_sheet(frames: np.ndarray, rows) -> np.ndarray:
    """``frames (F, H, W, 3)`` uint8 RGB; ``rows`` lists of frame indices -> one BGR image, labelled."""
    h, w = frames.shape[1:3]
    scale = max(1, 96 // h)
    cols = max(len(r) for r in rows)
    sheet = np.full((len(rows) * (h * scale + 4), cols * (w * scale + 2), 3), 255, np.uint8)
    for r, idx in enumerate(rows):
        for c, i in enumerate(idx):
            tile = cv2.resize(frames[i], (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
            tile = cv2.cvtColor(tile, cv2.COLOR_RGB2BGR)
            cv2.putText(tile, str(int(i)), (2, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            y, x = r * (h * scale + 4), c * (w * scale + 2)
            sheet[y : y + h * scale, x : x + w * scale] = tile
    return sheet
