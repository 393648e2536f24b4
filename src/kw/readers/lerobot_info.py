"""The schema of a LeRobot dataset's ``meta/info.json``, checked once when the file is read: whatever the reader
(:mod:`kw.readers.lerobot`) or ``prepare`` later takes from it has the type and range it expects, so a malformed file is
one :class:`LerobotFormatError` naming the file and key, never a ``TypeError`` or ``KeyError`` from deep inside.

Checked (LeRobot's own layout, ``lerobot.datasets.utils``):

- the file is a JSON object; ``codebase_version`` one of :data:`VERSIONS`;
- ``fps`` a positive number (at most :data:`MAX_FPS`; not NaN); ``chunks_size`` (if given) a positive integer;
- ``features`` a mapping of feature name -> mapping with a string ``dtype`` and (if given) a ``shape`` of
  non-negative integers;
- ``data_path`` and ``video_path`` (the latter needed when a feature has ``dtype: video``) path templates whose only
  placeholders are those LeRobot formats them with (:data:`PLACEHOLDERS`, plus ``video_key`` for videos), each with no
  conversion and an integer format spec (``{episode_index:06d}``); formatted, a path must stay inside the dataset
  folder (no absolute path, no ``..`` above it): :func:`format_path`, used for every path the reader builds.
"""

from __future__ import annotations

import json
import posixpath
import re
import string
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Tuple

from kw.readers.libero import RawFormatError

VERSIONS = ("v2.0", "v2.1", "v3.0")
INFO = Path("meta") / "info.json"
# The fields LeRobot formats data_path / video_path with: v2.x one file per episode, v3.0 files of many episodes
PLACEHOLDERS: Dict[str, Tuple[str, ...]] = {
    "v2.0": ("episode_chunk", "episode_index"),
    "v2.1": ("episode_chunk", "episode_index"),
    "v3.0": ("chunk_index", "file_index"),
}
VIDEO_KEY = "video_key"  # video_path only: the video feature's name
MAX_FPS = 1e6  # frames per second; more is a typo (and float() of a 400-digit integer overflows)
DEFAULT_CHUNKS_SIZE = 1000  # episodes per chunk folder when info.json does not say (LeRobot's DEFAULT_CHUNK_SIZE)
# A format spec for an integer field ([[fill]align][sign][#][0][width][,|_][type]), a width of at most 2 digits; and
# for video_key (a string): [[fill]align][width][s]
_INT_SPEC = re.compile(r"(?:[^{}]?[<>=^])?[-+ ]?#?0?\d{0,2}[,_]?[bdoxXn]?")
_STR_SPEC = re.compile(r"(?:[^{}]?[<>^])?\d{0,2}s?")


class LerobotFormatError(RawFormatError):
    """A LeRobot dataset or episode that does not follow the layout: names the file, episode and key."""


def read_info(root: str | Path) -> dict:
    """A dataset's ``meta/info.json`` as a dict, its schema checked (:func:`check_info`)."""
    path = Path(root) / INFO
    if not path.is_file():
        raise LerobotFormatError(root, None, None, f"not a LeRobot dataset ({INFO} not found)")
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as err:
        raise LerobotFormatError(path, None, None, f"unreadable JSON ({err})") from None
    check_info(info, path)
    return info


def video_keys(info: Mapping) -> List[str]:
    """The features stored as videos (``dtype: video``) of a checked ``info``."""
    return [k for k, f in info["features"].items() if f["dtype"] == "video"]


def check_info(info, path: Path) -> None:
    """One :class:`LerobotFormatError` naming ``path`` and the key unless ``info`` follows the schema above."""

    def fail(key: Optional[str], problem: str):
        raise LerobotFormatError(path, None, key, problem)

    if not isinstance(info, dict):
        fail(None, f"expected a JSON object, got {_kind(info)}")
    for key in ("codebase_version", "fps", "features", "data_path"):
        if key not in info:
            fail(key, "missing")
    version = info["codebase_version"]
    if version not in VERSIONS:  # a list or dict is not in it either
        fail("codebase_version", f"{version!r} is not supported (expected one of {', '.join(VERSIONS)})")
    fps = info["fps"]
    if not (_is_number(fps) and 0 < fps <= MAX_FPS):  # NaN too (Python's json reads NaN and Infinity)
        fail("fps", f"{fps!r}, expected a positive number of frames per second (at most {MAX_FPS:g})")
    if "chunks_size" in info and not (_is_int(info["chunks_size"]) and info["chunks_size"] > 0):
        fail("chunks_size", f"{info['chunks_size']!r}, expected a positive integer (episodes per chunk)")
    features = info["features"]
    if not isinstance(features, dict):
        fail("features", f"expected a mapping of feature name -> its description, got {_kind(features)}")
    for name, feature in features.items():
        if not isinstance(feature, dict):
            fail(f"features.{name}", f"expected a mapping (dtype, shape, ...), got {_kind(feature)}")
        if not isinstance(feature.get("dtype"), str):
            fail(f"features.{name}.dtype", f"{feature.get('dtype')!r}, expected a string (float32, image, video, ...)")
        shape = feature.get("shape", [])
        if not isinstance(shape, list) or not all(_is_int(n) and n >= 0 for n in shape):
            fail(f"features.{name}.shape", f"{shape!r}, expected a list of non-negative integers")
    fields = {name: 0 for name in PLACEHOLDERS[version]}
    _check_template(path, "data_path", info["data_path"], version, [fields])
    videos = video_keys(info)
    if info.get("video_path") is None:
        if videos:
            fail("video_path", f"missing (the dataset has video features: {', '.join(videos)})")
    else:
        _check_template(
            path, "video_path", info["video_path"], version, [{**fields, VIDEO_KEY: k} for k in videos or ["video"]]
        )


def format_path(root: Path, info_path: Path, key: str, template: str, fields: Mapping[str, object]) -> Path:
    """``root / template.format(**fields)`` (``template`` is info.json's ``key``, checked by :func:`check_info`);
    a result outside ``root`` is an error naming the key."""
    text = template.format(**fields)
    inside = posixpath.normpath(text)
    if "\0" in text:
        raise LerobotFormatError(info_path, None, key, f"{template!r} formats to {text!r}, a path with a NUL character")
    if posixpath.isabs(inside) or inside == ".." or inside.startswith("../"):
        raise LerobotFormatError(
            info_path,
            None,
            key,
            f"{template!r} points outside the dataset folder (to {text!r}); expected a path relative to it, inside it",
        )
    return root / inside


def _check_template(path: Path, key: str, template, version: str, samples: List[dict]) -> None:
    """``template`` is a string whose placeholders are the sample's fields, each formatted as its kind allows, and
    every sample formats to a path inside the dataset folder."""
    allowed = PLACEHOLDERS[version] + ((VIDEO_KEY,) if key == "video_path" else ())
    expected = f"LeRobot {version} defines {', '.join('{' + a + '}' for a in allowed)}"
    if not isinstance(template, str) or not template.strip():
        raise LerobotFormatError(path, None, key, f"{template!r}, expected a path template ({expected})")
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as err:
        raise LerobotFormatError(path, None, key, f"malformed template {template!r} ({err})") from None
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        if name not in allowed:
            raise LerobotFormatError(path, None, key, f"unknown placeholder {{{name}}} in {template!r} ({expected})")
        pattern = _STR_SPEC if name == VIDEO_KEY else _INT_SPEC
        if conversion is not None or not pattern.fullmatch(spec):
            shown = "{" + name + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}"
            like = "{video_key}" if name == VIDEO_KEY else f"{{{name}}} or {{{name}:06d}}"
            raise LerobotFormatError(
                path,
                None,
                key,
                f"{shown} in {template!r}: expected {like} (no conversion, "
                f"{'a string' if name == VIDEO_KEY else 'an integer'} format)",
            )
    for sample in samples:
        try:
            format_path(path.parent.parent, path, key, template, sample)
        except LerobotFormatError:
            raise
        except (ValueError, TypeError, KeyError, IndexError, AttributeError) as err:  # e.g. {episode_index:,n}
            raise LerobotFormatError(path, None, key, f"{template!r} does not format ({err})") from None


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _kind(value) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", type(None): "null", bool: "a boolean"}.get(
        type(value), f"a number ({value!r})"
    )
