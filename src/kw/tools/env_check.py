"""Set-up check run by ``make install``: the environment's torch and torchvision must work together.

``transformers`` imports torchvision whenever it is installed (for its image processors, which the gap estimator's
ResNet uses). A torchvision built for another torch fails at that import, often with ``operator torchvision::nms
does not exist``, deep inside the first training stage. A matching pair (a user's CUDA environment) is fine; no
torchvision is fine too. ``python -m kw.tools.env_check`` exits 1 with the reason when the pair does not import.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import sys
from typing import Optional


def torchvision_problem() -> Optional[str]:
    """None when torchvision is absent or imports beside this torch; else one line saying why it does not."""
    if importlib.util.find_spec("torchvision") is None:
        return None
    import torch

    try:
        import torchvision  # noqa: F401
    except Exception as err:  # whatever a mismatched build raises (RuntimeError, ImportError, OSError)
        try:
            version = importlib.metadata.version("torchvision")
        except importlib.metadata.PackageNotFoundError:
            version = "?"
        return (
            f"torchvision {version} does not import beside torch {torch.__version__} "
            f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}): install the torchvision "
            "built for this torch, or `pip uninstall torchvision`"
        )
    return None


def main() -> int:
    problem = torchvision_problem()
    if problem:
        print(f"kw set-up: {problem}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
