"""Hydra composition of ``params.yaml`` from ``conf/``.

``conf/config.yaml`` holds every default; ``conf/profile/<name>.yaml`` (``tiny``, ``smoke``, ``full``) override
them. ``dvc exp run -S key=value`` composes the same way (DVC's hydra integration, enabled in ``.dvc/config``),
but plain ``dvc repro`` reads the committed ``params.yaml`` as it is: ``kw params`` rewrites it, and a test
fails when it differs from the composed default. The text is produced exactly as DVC produces it
(``OmegaConf.to_yaml`` of the resolved composition), so the two never disagree by formatting.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

CONFIG_NAME = "config"


def default_config_dir() -> Path:
    """``conf/`` of the repository this package is installed from (editable install) or the working directory."""
    here = Path(__file__).resolve().parents[2] / "conf"
    return here if here.is_dir() else Path.cwd() / "conf"


def compose_params(overrides: Sequence[str] = (), config_dir: str | Path | None = None) -> str:
    """The YAML text of ``params.yaml`` composed from ``config_dir`` with hydra ``overrides``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    config_dir = Path(config_dir or default_config_dir()).resolve()
    with initialize_config_dir(config_dir=str(config_dir), version_base=None):
        cfg = compose(config_name=CONFIG_NAME, overrides=list(overrides))
    OmegaConf.resolve(cfg)
    return OmegaConf.to_yaml(cfg)
