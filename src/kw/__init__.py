"""keyworld: key-frame world models for robot manipulation.

The library behind the DVC pipeline in ``dvc.yaml``: LIBERO data handling (``kw.data``), configuration
(``kw.config``), atomic artifact I/O (``kw.io``) and the hydra composition of ``params.yaml`` (``kw.params``).
"""

__version__ = "0.1.0"
