# Composed by hydra into params.yaml (`make params`; `dvc exp run -S key=value` composes it the same way).
# No defaults are written here: each stage's defaults are its config dataclass's fields, beside the code that
# reads them (src/kw/<step>/config.py), gathered as the schema `kw_schema` (kw.tools.params.Params; DVC finds it
# through hydra_plugins/kw_schema.py). A profile (conf/profile/<name>.yaml) overrides what it changes; choose one
# with -S profile=smoke. The schema makes composition strict: an unknown key or a value of the wrong type fails.
defaults:
  - kw_schema
  - _self_
  - launch: python  # how the trainings and the rollout start: conf/launch/<name>.yaml (kw.tools.launch)
  - profile: tiny
