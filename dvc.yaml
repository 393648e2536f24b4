# The keyworld pipeline. Params come from params.yaml (composed from conf/ by hydra: `make params`).
# Each stage lists its script, the library modules it runs and only the params sections it reads.
# ${weight_deps.*}: the pretrained weights a stage reads (derived from the model params; src/kw/weights.py when a
# profile uses none), content-hashed like any dep, so replacing a file under weights/ reruns what uses it.
# checkpoints/<stage> (a training stage's resume state, argument 4 or 5) is deliberately not an output: DVC
# leaves it alone between runs (a killed run resumes from it) and it is not pushed to or pulled from remotes.
stages:
  # One stage (simulate@raw) when data.source=simulate, none when data.source=libero: `data.simulate_stages` is
  # derived from data.source (kw.data.config), and DVC has no conditional stages.
  simulate:
    foreach: ${data.simulate_stages}
    do:
      cmd: python stages/simulate.py ${item} reports/simulate metrics/simulate.json
      deps:
        - stages/simulate.py
        - src/kw/__init__.py
        - src/kw/config.py
        - src/kw/data/cameras.py
        - src/kw/errors.py
        - src/kw/faults.py
        - src/kw/io.py
        - src/kw/readers/guarded.py
        - src/kw/readers/libero.py
        - src/kw/simulation
        - src/kw/visual/sheets.py
      params:
        - simulate
      outs:
        - ${item}
        - reports/simulate
      metrics:
        - metrics/simulate.json:
            cache: false

  # data.raw_root: data/raw (simulate's output) or, with data.source=libero / lerobot, data.libero_root /
  # data.lerobot_root, an absolute path outside the repository that DVC tracks as an external dependency (hashed in
  # place, no copy). data.source picks the reader (LIBERO task files or LeRobot datasets), data.lerobot its columns.
  prepare:
    cmd: python stages/prepare.py "${data.raw_root}" data/prepared metrics/prepare.json
    deps:
      - stages/prepare.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/readers
      - ${data.raw_root}
    params:
      - prepare
      - data.source
      - data.lerobot
    outs:
      - data/prepared
    metrics:
      - metrics/prepare.json:
          cache: false

  keyframes:
    cmd: python stages/keyframes.py data/prepared data/keyframes reports/keyframes metrics/keyframes.json
    deps:
      - stages/keyframes.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/episodes.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/keyframes
      - src/kw/readers/guarded.py
      - src/kw/readers/libero.py
      - src/kw/visual/sheets.py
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
    cmd: ${launch.command} stages/train_gap.py data/prepared data/keyframes models/gap checkpoints/train_gap dvclive/train_gap
    deps:
      - stages/train_gap.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/gaps
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/visual/tensors.py
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - ${weight_deps.gap}
    params:
      - train_gap
    outs:
      - models/gap
    metrics:
      - dvclive/train_gap/metrics.json:
          cache: false
    plots:
      - dvclive/train_gap/plots/metrics:
          cache: false
          x: step

  train_interp:
    cmd: ${launch.command} stages/train_interp.py data/prepared data/keyframes models/interp checkpoints/train_interp dvclive/train_interp
    deps:
      - stages/train_interp.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/interp/config.py
      - src/kw/interp/film.py
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/visual/tensors.py
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - ${weight_deps.interp}
    params:
      - train_interp
    outs:
      - models/interp
    metrics:
      - dvclive/train_interp/metrics.json:
          cache: false
    plots:
      - dvclive/train_interp/plots/metrics:
          cache: false
          x: step

  train_vae:
    cmd: ${launch.command} stages/train_vae.py data/prepared models/vae checkpoints/train_vae dvclive/train_vae
    deps:
      - stages/train_vae.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/cameras.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/generator
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/visual/tensors.py
      - src/kw/weights.py
      - data/prepared
      - ${weight_deps.vae}
    params:
      - train_vae
    outs:
      - models/vae
    metrics:
      - dvclive/train_vae/metrics.json:
          cache: false
    plots:
      - dvclive/train_vae/plots/metrics:
          cache: false
          x: step

  train_generator:
    cmd: ${launch.command} stages/train_generator.py data/prepared data/keyframes models/vae models/generator checkpoints/train_generator dvclive/train_generator "${data.raw_root}"
    deps:
      - stages/train_generator.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/cameras.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/generator
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/training
      - src/kw/visual/tensors.py
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - models/vae
      - ${data.raw_root}
      - ${weight_deps.vae}
      - ${weight_deps.generator}
    params:
      - train_generator
      - train_vae.model
    outs:
      - models/generator
    metrics:
      - dvclive/train_generator/metrics.json:
          cache: false
    plots:
      - dvclive/train_generator/plots/metrics:
          cache: false
          x: step

  rollout:
    cmd: ${launch.command} stages/rollout.py data/prepared data/keyframes models/vae models/generator models/gap models/interp data/rollout
    deps:
      - stages/rollout.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/counting.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/faults.py
      - src/kw/gaps
      - src/kw/generator/config.py
      - src/kw/generator/latent_head.py
      - src/kw/generator/locator.py
      - src/kw/generator/lora.py
      - src/kw/generator/model.py
      - src/kw/generator/patch_vae.py
      - src/kw/generator/text.py
      - src/kw/generator/transport.py
      - src/kw/generator/vae.py
      - src/kw/interp
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/rollout/config.py
      - src/kw/rollout/parts.py
      - src/kw/rollout/pipeline.py
      - src/kw/rollout/references.py
      - src/kw/rollout/rollout.py
      - src/kw/training/config.py
      - src/kw/visual/tensors.py
      - src/kw/weights.py
      - data/prepared
      - data/keyframes
      - models/vae
      - models/generator
      - models/gap
      - models/interp
      - ${weight_deps.vae}
      - ${weight_deps.generator}
    params:
      - rollout
    outs:
      - data/rollout

  evaluate:
    cmd: python stages/evaluate.py "${data.raw_root}" data/prepared data/keyframes data/rollout metrics/eval.json metrics/timing.json metrics/claims.json reports/evaluate
    deps:
      - stages/evaluate.py
      - src/kw/__init__.py
      - src/kw/data/cameras.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/evaluation/evaluate.py
      - src/kw/evaluation/intervals.py
      - src/kw/evaluation/judge.py
      - src/kw/evaluation/quality.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - ${data.raw_root}
      - data/prepared
      - data/keyframes
      - data/rollout
    outs:
      - reports/evaluate
    metrics:
      - metrics/eval.json:
          cache: false
      - metrics/timing.json:
          cache: false
      - metrics/claims.json:
          cache: false

  report:
    cmd: python stages/report.py metrics/eval.json metrics/timing.json metrics/claims.json data/prepared data/keyframes data/rollout dvclive reports/keyframes reports/index.html reports/site
    deps:
      - stages/report.py
      - src/kw/__init__.py
      - src/kw/config.py
      - src/kw/data/cameras.py
      - src/kw/data/prepared_split.py
      - src/kw/errors.py
      - src/kw/evaluation/evaluate.py
      - src/kw/evaluation/intervals.py
      - src/kw/evaluation/judge.py
      - src/kw/evaluation/quality.py
      - src/kw/faults.py
      - src/kw/io.py
      - src/kw/keyframes/selection.py
      - src/kw/report/conclusion.py
      - src/kw/report/config.py
      - src/kw/report/experiments.py
      - src/kw/report/paper_runs.py
      - src/kw/report/run_summary.py
      - src/kw/report/site.py
      - src/kw/visual/video.py
      - metrics/eval.json
      - metrics/timing.json
      - metrics/claims.json
      - data/prepared
      - data/keyframes
      - data/rollout
      - dvclive/train_vae/plots/metrics/loss.tsv
      - dvclive/train_generator/plots/metrics/loss.tsv
      - dvclive/train_gap/plots/metrics/loss.tsv
      - dvclive/train_interp/plots/metrics/loss.tsv
      - reports/keyframes
    params:
      - profile
      - report
    outs:
      - reports/index.html
      - reports/site
