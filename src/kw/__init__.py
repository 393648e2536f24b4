"""keyworld: key-frame world models for robot manipulation.

The library behind the DVC pipeline in ``dvc.yaml``; one subpackage per pipeline step, in DAG order:
``kw.data`` (simulate / LIBERO sources, prepare, the prepared format, cameras), ``kw.keyframes`` (RDP, the stage
logic, its figures), ``kw.generator`` (VAE, text encoder, transformer, latent cache, training), ``kw.gaps`` (gap
estimator), ``kw.interp`` (FILM), ``kw.training`` (the one loop, run bookkeeping, sample datasets),
``kw.rollout`` (key frames -> gaps -> in-between frames), ``kw.evaluation`` (quality, judge), ``kw.report``
(paper tables, shared figures) and ``kw.tools`` (CLI, params composition, metric check). The core beside them:
``kw.errors``, ``kw.config`` (strict config loading), ``kw.io`` (atomic artifacts), ``kw.faults``, ``kw.weights``.
See ``docs/architecture.md``.
"""

__version__ = "0.1.0"
