"""Tools around the pipeline: the ``kw`` CLI (``cli``), the composition and validation of ``params.yaml``
(``params``), DVC deps from import closures (``deps``), the CI metric check (``metric_check``), the smoke
copy CI runs (``smoke_copy``) and the set-up check of torch and torchvision (``env_check``)."""
