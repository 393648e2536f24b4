"""The ``kw`` command: the trained world model, the paper's experiments and the project's tools, beside the DVC
stages. ``kw --help`` lists the commands, users' first; ``kw <command> --help`` describes each argument once, with
its default. Bad input gives one line on stderr naming the file or value, and exit status 2, as the stages do.
Every command works on the repository the working directory is in (or the one ``--repo`` names), never on the
checkout the package was installed from."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kw.errors import InputError, disk_full, one_line


def _params(args: argparse.Namespace) -> int:
    from kw.tools.params import compose_params, validate

    from kw.tools.params import find_repo

    text = compose_params(args.overrides, args.config_dir or find_repo(args.repo) / "conf")
    validate(text, "composed params")  # every section as its stage will load it
    if args.get:
        import yaml

        value = yaml.safe_load(text)
        for part in args.get.split("."):
            if not isinstance(value, dict) or part not in value:
                raise InputError(f"kw params --get {args.get}: no key {part!r} in the composed params")
            value = value[part]
        print(value if not isinstance(value, (dict, list)) else yaml.safe_dump(value, sort_keys=False), end="\n")
        return 0
    if args.check:
        target = Path(args.output) if args.output else find_repo(args.repo) / "params.yaml"
        current = target.read_text(encoding="utf-8") if target.exists() else ""
        if current != text:
            print(f"{target} differs from the composition of conf/ (run `make params`)", file=sys.stderr)
            return 1
        print(f"{target} is up to date")
        return 0
    if args.output in (None, "-"):
        sys.stdout.write(text)
        return 0
    from kw.io import atomic_path

    refuse_while_dvc_runs(Path(args.output))
    with atomic_path(args.output) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return 0


def refuse_while_dvc_runs(target: Path) -> None:
    """Raise if a DVC command holds the lock of the repository that ``target`` is in, or one of its stages runs
    (``dvc repro`` and ``dvc exp run`` read params.yaml while they run, and DVC releases its lock while a stage's
    command runs; every stage holds :data:`kw.errors.STAGE_LOCK` meanwhile). Rewriting it under them mixes two
    configurations."""
    import fcntl

    from kw.errors import STAGE_LOCK

    for folder in [target.resolve().parent, *target.resolve().parents]:
        if not (folder / ".dvc").is_dir():
            continue
        for lock, who in ((folder / ".dvc" / "tmp" / "lock", "a DVC command"), (folder / STAGE_LOCK, "a stage")):
            if not lock.is_file():
                continue
            with open(lock, "a") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    raise InputError(
                        f"{target}: not written, {who} is running in {folder} (it holds {lock}); "
                        "print the composition with `kw params` (no --output)"
                    ) from None
                fcntl.flock(f, fcntl.LOCK_UN)
        return


def _deps(args: argparse.Namespace) -> int:
    from kw.tools.deps import sync_dvc_yaml

    root = Path(args.repo)
    if sync_dvc_yaml(root, check=args.check):
        print(f"{root / 'dvc.yaml'}: code deps are up to date")
        return 0
    if args.check:
        print(
            f"{root / 'dvc.yaml'}: code deps differ from the stages' import closures (run `kw deps`)", file=sys.stderr
        )
        return 1
    print(f"{root / 'dvc.yaml'}: code deps rewritten from the stages' import closures")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    import h5py

    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise InputError(f"{path}: not an HDF5 file (expected a LIBERO task file or a prepared split)")
    from kw.io import open_h5

    with open_h5(path, "LIBERO task file or prepared split") as f:
        if "frames" in f:
            from kw.data.prepared_split import PreparedDataset

            with PreparedDataset(path) as ds:
                print(
                    f"{path}: prepared split, {len(ds)} episodes x {ds.num_frames} frames at {ds.fps} Hz, "
                    f"frames {f['frames'].shape}, states {ds.state_names}"
                )
                for suite in sorted(set(ds.column("suite"))):
                    print(f"  {suite}: {ds.column('suite').count(suite)} episodes")
            return 0
    from kw.data.config import PrepareConfig
    from kw.readers.guarded import GuardedWorker, ReadAborted
    from kw.readers.libero import LiberoFormatError, task_file_steps

    timeout = PrepareConfig().read_timeout_s if args.timeout is None else args.timeout
    if not timeout > 0:
        raise InputError(f"--timeout={args.timeout}: must be > 0")
    with GuardedWorker(timeout) as worker:  # a corrupt file can hang libhdf5
        try:
            instruction, demos, lengths = worker.call(task_file_steps, path)
        except ReadAborted as err:
            raise LiberoFormatError(path, None, None, err.problem) from None
    print(
        f"{path}: LIBERO task file, instruction {instruction!r}, {len(demos)} demos, "
        f"steps min/max {min(lengths, default=0)}/{max(lengths, default=0)}"
    )
    return 0


def _smoke_copy(args: argparse.Namespace) -> int:
    from kw.tools.smoke_copy import make_smoke_copy

    print(make_smoke_copy(args.source, args.dest, args.profile))
    return 0


def _dry_weights(args: argparse.Namespace) -> int:
    from kw.tools.dry_weights import write_dry_weights

    for path in write_dry_weights(args.params):
        print(f"wrote {path}")
    return 0


def _check_metrics(args: argparse.Namespace) -> int:
    from kw.tools.metric_check import FAILING, check

    for name in ("baseline", "rules"):
        if not Path(getattr(args, name)).is_file():
            raise InputError(f"--{name}={getattr(args, name)}: no such file")
    if not (Path(args.repo) / args.metrics).is_file():
        raise InputError(f"--repo={args.repo}: {args.metrics} not found (run `dvc repro` there first)")
    findings = check(args.repo, args.metrics, args.baseline, args.rules)
    bad = [f for f in findings if f.status in FAILING]
    for f in findings:
        if f.status not in ("ok", "ignored") or args.verbose:
            print(f.line())
    print(
        f"{len(findings)} metrics compared with {args.baseline}: {len(bad)} regressions, missing or unfailable, "
        f"{sum(f.status == 'improved' for f in findings)} improved, "
        f"{sum(f.status == 'unchecked' for f in findings)} unchecked"
    )
    return 1 if bad else 0


def _paper(args: argparse.Namespace) -> int:
    from kw.report.paper import write_report
    from kw.report.paper_runs import RUNS, VARIANTS, load_runs, run_variants

    if not args.no_run:
        chosen = [v for v in VARIANTS if not args.only or v.name in args.only]
        failed = run_variants(".", chosen, args.set, jobs=args.jobs)
        if failed and len(failed) == len(chosen):
            raise InputError(f"every variant failed ({', '.join(failed)}): see {RUNS}/<name>/failed.log")
    elif not RUNS.is_dir() or not load_runs(RUNS):
        raise InputError(f"{RUNS}: no variant results yet; run `kw paper` (or `make paper`) without --no-run first")
    print(write_report("."))
    return 0


def _predict(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    from kw.config import load_section
    from kw.rollout.config import RolloutConfig
    from kw.rollout.predict import run_predict

    import tempfile

    if args.out is None:
        raise InputError("--output is required: the folder for video.mp4, keyframes.png and prediction.json")
    if args.params is not None and not Path(args.params).is_file():
        raise InputError(f"--params={args.params}: no such file")
    if args.exp is not None and args.models is not None:
        raise InputError("--exp and --models both given: the experiment's models or a folder, not both")
    with tempfile.TemporaryDirectory(prefix="kw-exp-") as scratch:
        models, params, commit = args.models or "models", args.params, None
        if args.exp is not None:  # that run's models and params, from DVC's cache; the workspace is not touched
            from kw.report.experiments import fetch_experiment

            models, exp_params, commit = fetch_experiment(".", args.exp, scratch)
            params = params or exp_params
        params = params or ("params.yaml" if Path("params.yaml").is_file() else None)
        cfg = load_section(RolloutConfig, "rollout", params) if params else RolloutConfig()
        if args.steps is not None:
            cfg = dataclasses.replace(cfg, num_inference_steps=args.steps)
        provenance = None if commit is None else {"experiment": args.exp, "experiment_commit": commit}
        record = run_predict(
            args.image, args.instruction, models, args.out, args.ratio, args.frames, cfg, args.seed, provenance
        )
    print(json.dumps({k: record[k] for k in ("keyframes", "keyframe_positions", "seconds")}))
    print(f"wrote {Path(args.out) / 'video.mp4'}, keyframes.png and prediction.json")
    return 0


def _docs_assets(args: argparse.Namespace) -> int:
    from kw.tools.docs_assets import write_docs_assets

    for path in write_docs_assets(args.repo):
        print(f"wrote {path}")
    return 0


def _docs_numbers(args: argparse.Namespace) -> int:
    from kw.tools.docs_numbers import pages, refresh_page

    repo = Path(args.repo)
    for page in pages(repo):
        changed = refresh_page(page, repo)
        if changed:
            print(f"{page.relative_to(repo)}: {changed} cells rewritten from metrics/ (reread the prose beside them)")
    return 0


def _convert_film(args: argparse.Namespace) -> int:
    from kw.tools.convert_film import convert_file

    print(convert_file(Path(args.src), Path(args.dest), args.kind))
    return 0


def _manual_export(args: argparse.Namespace) -> int:
    from kw.report import manual_check

    table = manual_check.export(
        Path(args.prepared) / "eval.h5", Path(args.rollout) / "rollout.h5", args.output, args.per_suite, args.scale
    )
    print(
        f"wrote {len(table)} videos and {Path(args.output) / manual_check.LABELS}: fill its "
        f"{manual_check.ANSWER} column with yes or no, then `kw manual-check score`"
    )
    return 0


def _manual_score(args: argparse.Namespace) -> int:
    from kw.report import manual_check

    metrics = manual_check.write_scores(args.labels, args.output, Path(args.rollout) / "rollout.h5")
    overall = metrics.get("keyworld/object_accuracy")  # held-out suites only: absent if only seen tasks were scored
    suites = {k.split("/")[1]: v for k, v in metrics.items() if k.count("/") == 2}
    shown = [f"held-out suites {overall:.3f} over {metrics['episodes']} episodes"] if overall is not None else []
    shown += [f"{suite} {value:.3f}" for suite, value in sorted(suites.items())]
    print(f"{args.output}: object accuracy by hand: {', '.join(shown)}")
    return 0


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Each default shown once: appended as ``(default: X)`` unless the help already says what the default is,
    and not for flags or unset options."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        unset = (
            action.default is None
            or action.default is False
            or action.default is argparse.SUPPRESS
            or action.default == []
        )  # identity: a default of 0 is shown (0 == False)
        if "default" in text or "%(default)" in text or unset or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


USER_COMMANDS = "predict, paper, manual-check, inspect, params"


def build_parser() -> argparse.ArgumentParser:
    from kw import __version__

    parser = argparse.ArgumentParser(
        prog="kw",
        formatter_class=HelpFormatter,
        description="keyworld: key-frame world models for robot manipulation. Run the pipeline with `dvc repro`; "
        "these commands use what it made.",
        epilog=f"For users: {USER_COMMANDS}. For developers and CI: check-metrics, deps, smoke-copy, dry-weights, "
        "docs-assets, docs-numbers, convert-film. `kw <command> --help` describes each.",
    )
    parser.add_argument("--version", action="version", version=f"kw {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="<command>")

    def command(name: str, text: str, parent=sub) -> argparse.ArgumentParser:
        return parent.add_parser(
            name, help=text, description=text[0].upper() + text[1:] + ".", formatter_class=HelpFormatter
        )

    # for users, in the order of a first session
    p = command("predict", "imagine a video from your own first frame and instruction with the trained models")
    p.add_argument(
        "--image",
        required=True,
        help="first frame (PNG, JPEG, ...; any size: centre-cropped to the model's aspect, then resized)",
    )
    p.add_argument(
        "--instruction", required=True, help='what the robot should do, e.g. "put the red cube on the pink plate"'
    )
    p.add_argument(
        "--output", dest="out", default=None, help="folder for video.mp4, keyframes.png and prediction.json (required)"
    )
    p.add_argument("--out", dest="out", help=argparse.SUPPRESS)  # the older spelling, still accepted
    p.add_argument(
        "--models", default=None, help="folder with vae/ generator/ gap/ interp/ (default: the workspace's models/)"
    )
    p.add_argument(
        "--exp",
        default=None,
        help="a DVC experiment's name (dvc exp run -n NAME): its models and "
        "params, from the cache, instead of --models",
    )
    p.add_argument(
        "--ratio",
        type=float,
        default=None,
        help="key-frame share of --frames (default: the key-frame count the generator was trained with)",
    )
    p.add_argument("--frames", type=int, default=81, help="frames of the video (the prepared episodes' length)")
    p.add_argument(
        "--steps", type=int, default=None, help="sampling steps (default: rollout.num_inference_steps of the params)"
    )
    p.add_argument(
        "--params",
        default=None,
        help="params file whose rollout section sets sampling (default: "
        "./params.yaml if there is one, else the built-in defaults)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sampling noise: the same seed, the same video")
    p.set_defaults(func=_predict)
    p = command("paper", "run KeyWorld-10/20/40, Uniform-20 and frame-to-frame, then write reports/paper")
    p.add_argument("--no-run", action="store_true", help="only rebuild the report from reports/paper/runs")
    from kw.report.paper_runs import VARIANTS

    p.add_argument(
        "--only",
        nargs="*",
        choices=[v.name for v in VARIANTS],
        metavar="VARIANT",
        help=f"variants to run, of {', '.join(v.name for v in VARIANTS)} (default: all five)",
    )
    p.add_argument(
        "-j",
        "--jobs",
        type=int,
        default=1,
        help="DVC queue workers running variants at once (default 1; each shares the CPU's threads)",
    )
    p.add_argument(
        "-S",
        "--set",
        action="append",
        default=[],
        metavar="OVERRIDE",
        help="an extra override for every variant, e.g. -S profile=smoke (repeatable)",
    )
    p.set_defaults(func=_paper)
    p = command(
        "manual-check",
        "judge object accuracy by hand (real LIBERO): export videos and labels.csv, then score the answers",
    )
    actions = p.add_subparsers(dest="action", required=True, metavar="<action>")
    e = command("export", "write videos (ground truth | KeyWorld) and a labels.csv to fill in", actions)
    e.add_argument("--output", default="manual_check", help="new folder for the videos and labels.csv")
    e.add_argument("--per-suite", type=int, default=5, help="episodes per held-out suite")
    e.add_argument("--scale", type=int, default=3, help="video enlargement (nearest neighbour)")
    e.add_argument("--prepared", default="data/prepared", help="the prepared data (its eval.h5)")
    e.add_argument("--rollout", default="data/rollout", help="the rollout (its rollout.h5)")
    e.set_defaults(func=_manual_export)
    c = command("score", "score a filled labels.csv: object accuracy, overall and per suite", actions)
    c.add_argument("labels", help="the filled labels.csv of an export")
    c.add_argument("--output", default="metrics/manual_check.json", help="metrics file to write")
    c.add_argument(
        "--rollout", default="data/rollout", help="the rollout the export was made from (checked by its MD5)"
    )
    c.set_defaults(func=_manual_score)
    p = command("inspect", "summarise a LIBERO task file or a prepared split")
    p.add_argument("file", help="a LIBERO *_demo.hdf5 task file, or data/prepared/{train,eval}.h5")
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="seconds a read may take before the file is called corrupt (default: prepare.read_timeout_s's)",
    )
    p.set_defaults(func=_inspect)
    p = command("params", "compose params.yaml from conf/ with hydra")
    p.add_argument("overrides", nargs="*", help="hydra overrides, e.g. profile=smoke keyframe_ratio=0.1")
    p.add_argument(
        "-o",
        "--output",
        default=None,
        help="file to write (refused while a DVC command runs); without it, print to stdout",
    )
    p.add_argument(
        "--repo",
        default=None,
        help="the repository whose conf/ is composed (default: the one the working directory is in)",
    )
    p.add_argument("--config-dir", default=None, help="another hydra config folder instead of the repository's conf/")
    p.add_argument(
        "--check",
        action="store_true",
        help="exit 1 if --output (the repository's params.yaml if not given) differs from the composition",
    )
    p.add_argument(
        "--get",
        default=None,
        metavar="KEY",
        help="print one value of the composition, e.g. launch.command (for scripts)",
    )
    p.set_defaults(func=_params)
    # for developers and CI
    p = command("check-metrics", "compare a run's metrics with a committed baseline (dvc metrics diff)")
    p.add_argument("--repo", required=True, help="the repository (git + DVC working copy) holding the new metrics")
    p.add_argument("--metrics", default="metrics/eval.json", help="the metrics file, relative to --repo")
    p.add_argument("--baseline", default=".ci/smoke_baseline.json", help="baseline metrics file")
    p.add_argument("--rules", default=".ci/metric_rules.yaml", help="tolerance rules")
    p.add_argument("--verbose", action="store_true", help="also list the metrics that passed")
    p.set_defaults(func=_check_metrics)
    p = command("deps", "write each dvc.yaml stage's code deps from its import closure")
    p.add_argument("--repo", default=".", help="the repository whose dvc.yaml is written")
    p.add_argument("--check", action="store_true", help="exit 1 if dvc.yaml's code deps are out of date")
    p.set_defaults(func=_deps)
    p = command("smoke-copy", "make a git + DVC copy of this working tree on the smoke profile")
    p.add_argument("dest", help="new folder for the copy")
    p.add_argument("--source", default=".", help="the working tree to copy")
    p.add_argument("--profile", default="smoke", help="the copy's default profile (full_dry: the full-shape dry run)")
    p.set_defaults(func=_smoke_copy)
    p = command("dry-weights", "write random weights in the real layouts for the full_dry profile (make full-dry-run)")
    p.add_argument("--params", default="params.yaml", help="params composed with profile=full_dry")
    p.set_defaults(func=_dry_weights)
    p = command(
        "docs-assets", "render the README's GIF and report screenshot from the run's reports/ (make docs-assets)"
    )
    p.add_argument("--repo", default=".", help="the repository whose reports/ and docs/assets/ are used")
    p.set_defaults(func=_docs_assets)
    p = command("docs-numbers", "rewrite the README's and docs/' tables that quote metrics/ from the committed run")
    p.add_argument("--repo", default=".", help="the repository whose metrics/, README and docs/ are used")
    p.set_defaults(func=_docs_numbers)
    p = command("convert-film", "map a published FILM checkpoint to kw's FILM (strict), as safetensors")
    p.add_argument(
        "src",
        help="the official TF model's variables as .npz, or the PyTorch port's state_dict as "
        ".safetensors (how to make either: kw.tools.convert_film's docstring)",
    )
    p.add_argument("dest", help="output .safetensors, e.g. weights/film/film_net_style.safetensors")
    p.add_argument(
        "--kind", choices=("tf", "port"), default=None, help="source layout (default: read from the tensor names)"
    )
    p.set_defaults(func=_convert_film)
    return parser


def main(argv: list | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"kw {args.command}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as err:
        # a path the user gave (or a file it should hold) is missing or unusable: one line, as for InputError
        where = f"{err.filename}: " if err.filename else ""
        print(f"kw {args.command}: error: {one_line(where + str(err.strerror or err))}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as err:  # RuntimeError: libhdf5's failed writes (kw.errors.no_room)
        if disk_full(err) is None:
            raise
        print(f"kw {args.command}: error: {disk_full(err)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
