"""The ``kw`` command: library utilities beside the DVC stages.

    kw params [--output params.yaml] [--check] [OVERRIDE ...]   compose params.yaml from conf/ (hydra)
    kw inspect FILE                                             summarise a LIBERO task file or a prepared split
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kw.errors import InputError


def _params(args: argparse.Namespace) -> int:
    from kw.params import compose_params

    text = compose_params(args.overrides, args.config_dir)
    if args.check:
        current = Path(args.output).read_text(encoding="utf-8") if Path(args.output).exists() else ""
        if current != text:
            print(f"{args.output} differs from the composition of conf/ (run `make params`)", file=sys.stderr)
            return 1
        print(f"{args.output} is up to date")
        return 0
    if args.output == "-":
        sys.stdout.write(text)
    else:
        from kw.io import atomic_path

        with atomic_path(args.output) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    import h5py

    path = Path(args.file)
    with h5py.File(path, "r") as f:
        if "frames" in f:
            from kw.data.prepared import PreparedDataset

            with PreparedDataset(path) as ds:
                print(f"{path}: prepared split, {len(ds)} episodes x {ds.num_frames} frames at {ds.fps} Hz, "
                      f"frames {f['frames'].shape}, states {ds.state_names}")
                for suite in sorted(set(ds.column("suite"))):
                    print(f"  {suite}: {ds.column('suite').count(suite)} episodes")
            return 0
    from kw.data.libero import demo_keys, open_task_file, read_instruction

    with open_task_file(path) as f:
        demos = demo_keys(f, path)
        lengths = [f["data"][d]["actions"].shape[0] for d in demos]
        print(f"{path}: LIBERO task file, instruction {read_instruction(f, path)!r}, {len(demos)} demos, "
              f"steps min/max {min(lengths, default=0)}/{max(lengths, default=0)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kw", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("params", help="compose params.yaml from conf/ with hydra")
    p.add_argument("overrides", nargs="*", help="hydra overrides, e.g. profile=smoke keyframe_ratio=0.1")
    p.add_argument("--output", default="params.yaml", help="file to write ('-' for stdout)")
    p.add_argument("--config-dir", default=None, help="hydra config folder (default: the repository's conf/)")
    p.add_argument("--check", action="store_true", help="exit 1 if --output differs from the composition")
    p.set_defaults(func=_params)
    p = sub.add_parser("inspect", help="summarise a LIBERO task file or a prepared split")
    p.add_argument("file")
    p.set_defaults(func=_inspect)
    return parser


def main(argv: list | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"kw {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
