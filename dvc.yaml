# The keyworld pipeline. Params come from params.yaml (composed from conf/ by hydra: `make params`).
# Each stage lists its script, the library modules it runs and only the params sections it reads.
# checkpoints/<stage> (a training stage's resume state, argument 4 or 5) is deliberately not an output: DVC
# leaves it alone between runs (a killed run resumes from it) and it is not pushed to or pulled from remotes.
stages:
  simulate:
    cmd: python stages/simulate.py data/raw reports/simulate metrics/simulate.json
    deps:
      - stages/simulate.py
      - src/kw/config.py
      - src/kw/data/cameras.py
      - src/kw/data/config.py
      - src/kw/data/libero.py
      - src/kw/data/procedural.py
      - src/kw/data/sim_policy.py
      - src/kw/data/sim_report.py
      - src/kw/data/sim_scene.py
      - src/kw/data/sim_tasks.py
      - src/kw/data/simulate.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/report/sheets.py
    params:
      - simulate
    outs:
      - data/raw
      - reports/simulate
    metrics:
      - metrics/simulate.json:
          cache: false

  prepare:
    cmd: python stages/prepare.py data/raw data/prepared metrics/prepare.json
    deps:
      - stages/prepare.py
      - src/kw/config.py
      - src/kw/data/cameras.py
      - src/kw/data/config.py
      - src/kw/data/episodes.py
      - src/kw/data/libero.py
      - src/kw/data/prepare.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/io.py
      - data/raw
    params:
      - prepare
    outs:
      - data/prepared
    metrics:
      - metrics/prepare.json:
          cache: false

  keyframes:
    cmd: python stages/keyframes.py data/prepared data/keyframes reports/keyframes metrics/keyframes.json
    deps:
      - stages/keyframes.py
      - src/kw/config.py
      - src/kw/data/episodes.py
      - src/kw/data/libero.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/keyframes
      - src/kw/report/sheets.py
      - data/prepared
    params:
      - keyframe_ratio
      - keyframes
    outs:
      - data/keyframes
      - reports/keyframes
    metrics:
      - metrics/keyframes.json:
          cache: false

  train_gap:
    cmd: python stages/train_gap.py data/prepared data/keyframes models/gap checkpoints/train_gap plots/train_gap.csv
    deps:
      - stages/train_gap.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/gaps
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
    params:
      - train_gap
    outs:
      - models/gap
    plots:
      - plots/train_gap.csv:
          cache: false
          x: step
          y: loss

  train_interp:
    cmd: python stages/train_interp.py data/prepared data/keyframes models/interp checkpoints/train_interp plots/train_interp.csv
    deps:
      - stages/train_interp.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/interp
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
    params:
      - train_interp
    outs:
      - models/interp
    plots:
      - plots/train_interp.csv:
          cache: false
          x: step
          y: loss

  train_vae:
    cmd: python stages/train_vae.py data/prepared models/vae checkpoints/train_vae plots/train_vae.csv
    deps:
      - stages/train_vae.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/generator
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/weights.py
      - data/prepared
    params:
      - train_vae
    outs:
      - models/vae
    plots:
      - plots/train_vae.csv:
          cache: false
          x: step
          y: loss

  train_generator:
    cmd: python stages/train_generator.py data/prepared data/keyframes models/vae models/generator checkpoints/train_generator plots/train_generator.csv
    deps:
      - stages/train_generator.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/generator
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - models/vae
    params:
      - train_generator
      - train_vae.model
    outs:
      - models/generator
    plots:
      - plots/train_generator.csv:
          cache: false
          x: step
          y: loss

  rollout:
    cmd: python stages/rollout.py data/prepared data/keyframes models/vae models/generator models/gap models/interp data/rollout reports/rollout
    deps:
      - stages/rollout.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/gaps
      - src/kw/generator
      - src/kw/interp
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/report/video.py
      - src/kw/rollout/config.py
      - src/kw/rollout/parts.py
      - src/kw/rollout/rollout.py
      - src/kw/training
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - models/vae
      - models/generator
      - models/gap
      - models/interp
    params:
      - rollout
    outs:
      - data/rollout
      - reports/rollout

  evaluate:
    cmd: python stages/evaluate.py data/raw data/prepared data/keyframes data/rollout metrics/eval.json reports/evaluate
    deps:
      - stages/evaluate.py
      - src/kw/data/cameras.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/evaluation
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - data/raw
      - data/prepared
      - data/keyframes
      - data/rollout
    outs:
      - reports/evaluate
    metrics:
      - metrics/eval.json:
          cache: false
