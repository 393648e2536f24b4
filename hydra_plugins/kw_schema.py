"""Registers keyworld's params schema (``kw.tools.params.Params``) with hydra's ConfigStore.

Hydra imports every module of the ``hydra_plugins`` namespace when it scans for plugins; DVC's ``dvc exp run``
scans its ``hydra.plugins_path`` (the repository root by default) before composing ``conf/``, so this is how the
schema that ``conf/config.yaml`` names in its defaults list reaches DVC's composition.
"""

from kw.tools.params import register_schema

register_schema()
