"""Object-level accuracy, automated (the paper judged by hand whether the robot handled the right object).

From a video plus what the episode gives (the first frame the world model was conditioned on, every candidate
object's name and initial position, the target object and its destination, the camera's world-to-pixel matrix),
the judge decides which object the video moved **from where it stands in the given scene**:

1. each cube's reference colour comes from its name (``red_cube`` -> red, as a person reading the instruction
   knows it), else from the given first frame at the cube's projected initial position;
2. the cube's *place* is anchored to the given first frame, never to the video's own frame 0: the centroid of
   its colour's pixels there within ``2 * MOTION_FRACTION`` of the width of its projection, and a disc of
   radius ``MOTION_FRACTION`` of the width around it (or wider, to hold every pixel of the cube found there); its
   footprint is that disc's pixel count in the given frame;
3. in every frame, each cube's pixels are found by chromaticity (saturated pixels whose normalised rgb is within
   ``CHROMA_TOLERANCE`` of the reference, nearest reference wins: robust to shading);
4. a cube *moved* if the video shows it at its place at the start (one of the first ``START_FRAMES`` frames
   after frame 0 holds ``VISIBLE_SHARE`` of its footprint in the disc) and it has *left* that place at the end
   (the disc holds under ``LEFT_SHARE`` of its footprint, median over the last ``END_FRAMES`` frames) and was
   seen away from it (a cube hidden at its place by the arm has not moved); where it ends is the median of its
   centroid away from its place over the last ``END_FRAMES`` frames it is seen there. A video
   of another arrangement moves nothing that stands in the given scene, and a cube's colour painted onto its
   destination while the cube stays put is no motion. The verdict is *correct* when the moved cubes are exactly
   the task's targets (one, or two for two-step tasks), and *placed* when, in addition, each target's pixels
   outside its place end within ``PLACE_FRACTION`` of its destination's projection, and *carried* when, in
   addition to correct, each target is also seen in transit (:func:`in_transit`), not only gone from its place
   and present at its end (the evaluate stage does not report it yet: ``benchmarks/judge_visibility.py``).

The judge is itself measured: run on the ground-truth videos it should call (nearly) all of them correct; that
rate is reported beside every accuracy it produces. Conventions: videos ``(F, H, W, 3) uint8`` upright; pixel
coordinates ``(u, v)`` = (column, row); distances in pixels of the video; the ``world_to_pixel`` matrix maps to an
image of ``camera_size`` pixels and is rescaled to the video's size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Sequence

import numpy as np

NAMED_COLOURS = {
    "red": (0.9, 0.15, 0.15),
    "green": (0.15, 0.7, 0.2),
    "blue": (0.15, 0.3, 0.9),
    "yellow": (0.95, 0.8, 0.1),
    "orange": (1.0, 0.5, 0.0),
    "purple": (0.55, 0.2, 0.75),
}
CHROMA_TOLERANCE = 0.12  # distance in normalised rgb (r, g, b) / (r + g + b)
MIN_SATURATION = 0.35  # (max - min) / max: table, arm and shadows are below
MIN_PIXELS = 2  # fewer matching pixels: the cube is not visible in that frame
VISIBLE_SHARE = 0.5  # of the cube's first-frame pixel count
END_FRAMES = 5  # the end position is the median over the last frames where the cube is seen
MOTION_FRACTION = 0.06  # of the image width: the radius of a cube's place
PLACE_FRACTION = 0.12
START_FRAMES = 5  # frames after frame 0 in which the video must show the cube at its place
LEFT_SHARE = 0.6  # of the footprint: less left in its place at the end, and seen elsewhere, is "left"


@dataclass
class Verdict:
    moved: List[str]  # names of the cubes that moved, most displaced first (empty: no motion)
    correct: bool  # the moved cubes are exactly the targets
    placed: bool  # correct, and every target ends at its destination
    displacement: Dict[str, float]  # pixels, per cube
    carried: bool = False  # correct, and every target is seen in transit (not only gone here and present there)


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` -> normalised rgb ``(..., 3)`` (sums to 1)."""
    rgb = np.asarray(rgb, np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)


def reference_colours(frame: np.ndarray, names: Sequence[str], pixels: np.ndarray) -> np.ndarray:
    """Reference RGB ``(O, 3)`` per cube: from its colour word, else the median of the 3x3 patch of ``frame`` at
    its pixel ``(O, 2)``."""
    h, w = frame.shape[:2]
    out = []
    for name, (u, v) in zip(names, np.round(pixels).astype(int)):
        word = name.split("_")[0]
        if word in NAMED_COLOURS:
            out.append(np.array(NAMED_COLOURS[word]) * 255)
            continue
        u, v = np.clip(u, 1, w - 2), np.clip(v, 1, h - 2)
        out.append(np.median(frame[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).astype(np.float64), axis=0))
    return np.array(out)


def colour_masks(video: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """``(F, H, W, O) bool``: the pixels of ``video (F, H, W, 3)`` attributed to each reference colour ``(O, 3)``
    (saturated, within ``CHROMA_TOLERANCE`` in chromaticity, the nearest colour wins, the first on a tie).

    Written channel by channel and colour by colour: numpy's reductions over an axis of 3 or 4 cost ten times
    the arithmetic. The operations and their order are those of ``np.linalg.norm`` / ``max`` / ``argmin`` over
    those axes, so the masks are the same bit for bit (tested against that form)."""
    r, g, b = (video[..., c].astype(np.float64) for c in range(3))
    brightest = np.maximum(np.maximum(r, g), b)
    saturation = (brightest - np.minimum(np.minimum(r, g), b)) / np.maximum(brightest, 1e-6)
    total = np.maximum(r + g + b, 1e-6)
    chroma = (r / total, g / total, b / total)
    nearest = np.zeros(video.shape[:3], np.intp)
    best = None
    for o, reference in enumerate(chromaticity(colours)):
        dist = np.sqrt(
            (chroma[0] - reference[0]) ** 2 + (chroma[1] - reference[1]) ** 2 + (chroma[2] - reference[2]) ** 2
        )
        if best is None:
            best = dist
            continue
        closer = dist < best
        nearest[closer] = o
        best = np.where(closer, dist, best)
    close = (best < CHROMA_TOLERANCE) & (saturation > MIN_SATURATION)
    return close[..., None] & (nearest[..., None] == np.arange(len(colours)))


def _disc(h: int, w: int, centre: np.ndarray, radius: float) -> np.ndarray:
    """``(H, W) bool``: pixels within ``radius`` of ``centre (2,)`` (u, v)."""
    vs, us = np.mgrid[0:h, 0:w]
    return (us - centre[0]) ** 2 + (vs - centre[1]) ** 2 <= radius**2


def places(first_frame: np.ndarray, colours: np.ndarray, start_pixels: np.ndarray) -> tuple:
    """Each cube's place in the given ``first_frame (H, W, 3)``: ``(centres (O, 2), discs (O, H, W) bool,
    footprints (O,))``, the centroid of its colour near its projection ``start_pixels (O, 2)`` (the projection
    itself where none is seen), the disc around it and the disc's pixel count of that colour."""
    h, w = first_frame.shape[:2]
    masks = colour_masks(first_frame[None], colours)[0]
    centres, discs, footprints = [], [], []
    for o, pixel in enumerate(np.asarray(start_pixels, np.float64)):
        near = masks[..., o] & _disc(h, w, pixel, 2 * MOTION_FRACTION * w)
        vs, us = np.nonzero(near)
        centre = np.array([us.mean(), vs.mean()]) if len(us) else pixel
        # wide enough to hold every pixel of the cube found there (a cube of a few pixels at 32 px)
        reach = float(np.sqrt(((us - centre[0]) ** 2 + (vs - centre[1]) ** 2).max())) + 0.5 if len(us) else 0.0
        disc = _disc(h, w, centre, max(MOTION_FRACTION * w, reach))
        centres.append(centre)
        discs.append(disc)
        footprints.append(int((masks[..., o] & disc).sum()))
    return np.array(centres), np.array(discs), np.array(footprints)


def judge(
    video: np.ndarray,
    cubes: Sequence[str],
    start_pixels: np.ndarray,
    targets: Sequence[str],
    dest_pixels: np.ndarray,
    first_frame: np.ndarray,
    visible_share: float = VISIBLE_SHARE,
) -> Verdict:
    """Which cubes ``video (F, H, W, 3)`` moved from their places in the given ``first_frame (H, W, 3)``.
    ``start_pixels (O, 2)``: the cubes' initial projections (order of ``cubes``); ``targets`` the task's target
    cubes and ``dest_pixels (S, 2)`` their destinations' projections. ``displacement``: pixels from the place to
    where the cube was last seen outside it (0 where it did not leave). ``visible_share``: the share of its given-frame
    pixels a cube must show to be seen, at its place at the start and away from it at the end (the evaluate stage
    keeps :data:`VISIBLE_SHARE`; other values are for calibration, ``benchmarks/judge_visibility.py``)."""
    colours = reference_colours(first_frame, cubes, start_pixels)
    centres, discs, footprints = places(first_frame, colours, start_pixels)
    masks = colour_masks(video, colours)  # (F, H, W, O)
    width = video.shape[2]
    early = slice(1, 1 + START_FRAMES) if len(video) > 1 else slice(0, 1)
    displacement, end, transit = {}, {}, {}
    for o, name in enumerate(cubes):
        need = max(MIN_PIXELS, visible_share * footprints[o])
        inside = (masks[..., o] & discs[o]).sum(axis=(1, 2))  # (F,) pixels of its colour at its place
        at_start = footprints[o] > 0 and inside[early].max() >= need
        left = at_start and np.median(inside[-END_FRAMES:]) < LEFT_SHARE * footprints[o]
        outside = masks[..., o] & ~discs[o]  # (F, H, W) its colour elsewhere
        count = outside.sum(axis=(1, 2))
        seen = np.flatnonzero(count >= need)[-END_FRAMES:]  # the last frames it is seen away from its place
        if not left or not len(seen):  # gone from its place but seen nowhere else: hidden there (by the arm)
            displacement[name] = 0.0
            continue
        end[name] = np.median(centroids(outside, count, seen), axis=0)
        displacement[name] = float(np.linalg.norm(end[name] - centres[o]))
        transit[name] = in_transit(outside, count, need, centres[o], end[name], MOTION_FRACTION * width)
    moved = sorted((n for n in cubes if displacement[n] > 0), key=lambda n: -displacement[n])
    correct = set(moved) == set(targets)
    dest_pixels = np.asarray(dest_pixels, np.float64).reshape(-1, 2)
    placed = correct and all(
        t in end and np.linalg.norm(end[t] - d) < PLACE_FRACTION * width for t, d in zip(targets, dest_pixels)
    )
    carried = correct and all(transit.get(t, False) for t in targets)
    return Verdict(moved, bool(correct), bool(placed), displacement, bool(carried))


def centroids(mask: np.ndarray, count: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``(len(frames), 2)``: the ``(u, v)`` centroid of ``mask (F, H, W) bool`` in each of ``frames``, whose pixel
    counts ``count (F,)`` are > 0."""
    vs, us = np.mgrid[0 : mask.shape[1], 0 : mask.shape[2]]
    sums = np.stack([(mask[frames] * us).sum(axis=(1, 2)), (mask[frames] * vs).sum(axis=(1, 2))], -1)
    return sums / count[frames, None]


def in_transit(
    outside: np.ndarray, count: np.ndarray, need: float, place: np.ndarray, end: np.ndarray, radius: float
) -> bool:
    """Whether a cube is seen on its way: in some frame before the last ``END_FRAMES``, ``need`` of its pixels
    outside its place (``outside (F, H, W) bool``, ``count (F,)`` their number) with their centroid more than
    ``radius`` from both its ``place (2,)`` and where it ends (``end (2,)``). A cube that fades at its place while
    its colour appears at the destination (drawn there, not carried) is never in between."""
    frames = np.flatnonzero(count[: max(len(count) - END_FRAMES, 0)] >= need)
    if not len(frames):
        return False
    centroid = centroids(outside, count, frames)
    away = (np.linalg.norm(centroid - place, axis=1) > radius) & (np.linalg.norm(centroid - end, axis=1) > radius)
    return bool(away.any())
