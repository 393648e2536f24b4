"""`kw` subcommands on bad input: one line on stderr naming the file or value, exit status 2 (the bad-input table
of the CLI; the stages' is tests/test_bad_input.py). Also --version, help defaults, stdout params."""

from __future__ import annotations

import argparse
import fcntl
import subprocess
import sys

import cv2
import numpy as np
import pytest

from conftest import REPO, corrupt_global_heap
from libero_writer import marked_demo, write_libero
from kw.tools.cli import build_parser, main


def _write(rel: str, data: bytes):
    def setup(root):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)

    return setup


def _dangling_demo(root):
    import h5py

    with h5py.File(write_libero(root / "T_demo.hdf5", {"demo_0": marked_demo(90, size=16)}), "a") as f:
        f["data/demo_4"] = h5py.SoftLink("/gone")


def _truncated_split(root):
    from kw.data.prepared_split import PreparedEpisode, PreparedWriter

    with PreparedWriter(root / "eval.h5", 9, 16, 16, {"ee_pos": 3}, fps=16) as writer:
        for i in range(3):
            writer.append(
                PreparedEpisode(
                    np.zeros((9, 16, 16, 3), np.uint8),
                    {"ee_pos": np.zeros((9, 3))},
                    np.arange(9),
                    "task",
                    "libero_10",
                    "t",
                    "x.hdf5",
                    f"demo_{i}",
                    9,
                    9,
                )
            )
    data = (root / "eval.h5").read_bytes()
    (root / "eval.h5").write_bytes(data[: len(data) // 2])


def _fake_models(root):
    """An image and model folders whose configs are not models: an argument error must come before loading."""
    cv2.imwrite(str(root / "f.png"), np.zeros((8, 8, 3), np.uint8))
    for name in ("vae", "generator", "gap", "interp"):
        _write(f"models/{name}/config.json", b"{}")(root)
    _write("models/generator/meta.json", b'{"keyframes": 17, "height": 64, "width": 64}')(root)


CASES = [
    (
        "params bad value",
        ["params", "rollout.guidance_scale=0.5", "--config-dir", str(REPO / "conf")],
        None,
        "rollout.guidance_scale",
    ),
    ("inspect missing file", ["inspect", "missing.hdf5"], None, "missing.hdf5: no such file"),
    ("inspect not HDF5", ["inspect", "notes.hdf5"], _write("notes.hdf5", b"just text"), "notes.hdf5: not an HDF5 file"),
    (
        "inspect a truncated prepared split",
        ["inspect", "eval.h5"],
        _truncated_split,
        "eval.h5: LIBERO task file or prepared split is not a readable HDF5 file (truncated or corrupt?)",
    ),
    (
        "inspect a file that hangs libhdf5",
        ["inspect", "T_demo.hdf5", "--timeout", "2"],
        lambda root: corrupt_global_heap(write_libero(root / "T_demo.hdf5", {"demo_0": marked_demo(90, size=16)})),
        "T_demo.hdf5: reading did not finish within 2 s",
    ),
    (
        "inspect a dangling demo link",
        ["inspect", "T_demo.hdf5"],
        _dangling_demo,
        "T_demo.hdf5: demo_4: a soft link to /gone that points nowhere",
    ),
    ("deps without dvc.yaml", ["deps", "--repo", "nowhere"], None, "nowhere"),
    ("smoke-copy of a non-repository", ["smoke-copy", "dest", "--source", "nowhere"], None, "nowhere"),
    (
        "check-metrics default baseline missing",
        ["check-metrics", "--repo", "."],
        None,
        "--baseline=.ci/smoke_baseline.json: no such file",
    ),
    (
        "check-metrics run without metrics",
        ["check-metrics", "--repo", ".", "--baseline", "b.json", "--rules", "r.yaml"],
        lambda root: [_write("b.json", b"{}")(root), _write("r.yaml", b"rules: []")(root)],
        "metrics/eval.json not found",
    ),
    ("paper --no-run on a fresh tree", ["paper", "--no-run"], None, "reports/paper/runs: no variant results yet"),
    (
        "predict missing image",
        ["predict", "--image", "first.png", "--instruction", "x", "--out", "o"],
        None,
        "first.png: image not found",
    ),
    (
        "predict instruction not UTF-8",
        ["predict", "--image", "f.png", "--instruction", "red \udcff cube", "--out", "o"],
        None,
        "--instruction=red \\udcff cube: not valid UTF-8 text",
    ),
    (
        "predict too many frames",
        ["predict", "--image", "f.png", "--instruction", "x", "--frames", "10000000001", "--out", "o"],
        None,
        "--frames=10000000001: must be in [2, 2049]",
    ),
    (
        "predict seed past 64 bits",
        ["predict", "--image", "f.png", "--instruction", "x", "--seed", str(2**64), "--out", "o"],
        None,
        "--seed=18446744073709551616: must be in [0, 2**63 - 1]",
    ),
    (
        "predict unreadable image",
        ["predict", "--image", "notes.png", "--instruction", "x", "--out", "o"],
        _write("notes.png", b"just text"),
        "notes.png: not an image",
    ),
    (
        "predict missing params",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--params", "run.yaml"],
        None,
        "--params=run.yaml: no such file",
    ),
    (
        "predict empty instruction",
        ["predict", "--image", "first.png", "--instruction", " ", "--out", "o"],
        None,
        "--instruction is empty",
    ),
    (
        "predict without models",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--models", "nowhere"],
        lambda root: cv2.imwrite(str(root / "f.png"), np.zeros((8, 8, 3), np.uint8)),
        "nowhere: no trained models",
    ),
    (
        "predict unknown experiment",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--exp", "nosuch"],
        lambda root: subprocess.run(["git", "init", "-q"], cwd=root, check=True),
        "--exp=nosuch: no DVC experiment of that name",
    ),
    (
        "predict experiment outside a repo",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--exp", "nosuch"],
        None,
        "is not a git repository",
    ),
    (
        "predict experiment and models",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--exp", "e", "--models", "m"],
        None,
        "--exp and --models both given",
    ),
    (
        "predict --out is a file",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o"],
        lambda root: [_write("o", b"mine")(root), _fake_models(root)],
        "o: is a file, not a folder",
    ),
    (
        "predict --frames below the key frames",
        ["predict", "--image", "f.png", "--instruction", "x", "--out", "o", "--frames", "3"],
        _fake_models,
        "--frames=3: fewer frames than the 17 key frames to generate; pass --frames >= 17 or a --ratio",
    ),
    ("manual-check export --scale 0", ["manual-check", "export", "--scale", "0"], None, "--scale=0: must be in [1, 8]"),
    (
        "manual-check score corrupt export record",
        ["manual-check", "score", "mc/labels.csv", "--rollout", "r"],
        lambda root: [
            _write("mc/labels.csv", b"video,episode,suite,correct_object\na.mp4,0,libero_10,yes\n")(root),
            _write("mc/export.json", b'{"rollout_md5": ')(root),
        ],
        "mc/export.json: not valid JSON",
    ),
    (
        "convert-film missing checkpoint",
        ["convert-film", "film.npz", "out.safetensors"],
        None,
        "film.npz: checkpoint not found",
    ),
    (
        "convert-film pickled checkpoint",
        ["convert-film", "film_net_fp32.pt", "out.safetensors"],
        _write("film_net_fp32.pt", b"PK"),
        "film_net_fp32.pt: pickle/TorchScript archives are not opened here",
    ),
    (
        "convert-film foreign tensors",
        ["convert-film", "other.npz", "out.safetensors", "--kind", "tf"],
        lambda root: np.savez(root / "other.npz", **{"dense/kernel": np.zeros((2, 2))}),
        "other.npz",
    ),
]


@pytest.mark.parametrize("name,argv,setup,message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gives_one_line_and_exit_2(name, argv, setup, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    if setup:
        setup(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"kw {argv[0]}: error:"), err
    assert message in err, err


def test_params_prints_unless_told_where_and_refuses_to_write_under_a_running_dvc(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["params", "--config-dir", str(REPO / "conf"), "keyframe_ratio=0.1"]) == 0
    assert "keyframe_ratio: 0.1" in capsys.readouterr().out and not (tmp_path / "params.yaml").exists()
    (tmp_path / ".dvc" / "tmp").mkdir(parents=True)
    with open(tmp_path / ".dvc" / "tmp" / "lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # what `dvc repro` holds while it runs
        assert main(["params", "--config-dir", str(REPO / "conf"), "--output", "params.yaml"]) == 2
        assert "a DVC command is running" in capsys.readouterr().err
    assert not (tmp_path / "params.yaml").exists()
    # DVC lets go of its lock while a stage's command runs; the stage holds kw's own for as long
    from kw.errors import STAGE_LOCK, stage_lock

    with stage_lock():
        assert (tmp_path / STAGE_LOCK).is_file()
        assert main(["params", "--config-dir", str(REPO / "conf"), "--output", "params.yaml"]) == 2
        assert "a stage is running" in capsys.readouterr().err
    assert not (tmp_path / "params.yaml").exists()
    assert main(["params", "--config-dir", str(REPO / "conf"), "--output", "params.yaml"]) == 0  # lock released
    assert "keyframe_ratio: 0.2" in (tmp_path / "params.yaml").read_text()


def test_version_and_help_show_defaults():
    out = subprocess.run([sys.executable, "-m", "kw.tools.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip().startswith("kw 0.")
    out = subprocess.run(
        [sys.executable, "-m", "kw.tools.cli", "check-metrics", "--help"], capture_output=True, text=True
    )
    text = " ".join(out.stdout.split())  # argparse wraps at the terminal's width
    assert "(default: .ci/smoke_baseline.json)" in text and "(default: .ci/metric_rules.yaml)" in text


def _commands(parser):
    """``(name, parser)`` of every command and sub-command."""
    for action in parser._actions:  # argparse keeps its sub-parsers here; there is no public accessor
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                yield from ((f"{name} {n}", p) for n, p in _commands(sub))


def test_every_argument_is_described_and_each_default_shown_once():
    commands = dict(_commands(build_parser()))
    assert {"predict", "manual-check export", "manual-check score", "params", "inspect"} <= set(commands)
    for name, parser in commands.items():
        text = parser.format_help()
        assert "``" not in text and "(default: None)" not in text, name
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert action.help, f"kw {name}: {action.dest} has no help"
            shown = parser._get_formatter()._get_help_string(action)
            assert shown.replace("%(default)s", "X").count("(default") <= 1, f"kw {name} {action.dest}: {shown}"


# every command says what it does as an imperative, and --repo names the repository wherever it appears
VERBS = {
    "imagine",
    "run",
    "judge",
    "write",
    "score",
    "summarise",
    "compose",
    "compare",
    "make",
    "render",
    "rewrite",
    "map",
}


def test_each_command_is_described_by_a_verb_and_repo_always_names_the_repository():
    for name, parser in _commands(build_parser()):
        first = parser.description.split()[0].lower()
        assert first in VERBS, f"kw {name}: {parser.description!r} does not start with a verb"
        for action in parser._actions:
            if "--repo" in action.option_strings:
                assert action.help.startswith("the repository"), f"kw {name} --repo: {action.help}"


def test_the_command_list_puts_users_first():
    text = build_parser().format_help()
    listed = [
        line.split()[0]
        for line in text.split("<command>\n", 1)[1].split("options:")[0].splitlines()
        if line.startswith("    ") and not line.startswith("     ")
    ]
    assert listed[:5] == ["predict", "paper", "manual-check", "inspect", "params"], listed
    assert "``" not in text


def test_params_outside_a_repository_is_refused_not_taken_from_another_checkout(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["params"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == f"kw params: error: {tmp_path}: not in a keyworld repository (no dvc.yaml with conf/config.yaml "
        "here or above); cd into one or pass --repo"
    )
    assert main(["params", "--repo", str(REPO), "profile=smoke"]) == 0
    assert "profile: smoke" in capsys.readouterr().out
    monkeypatch.chdir(REPO / "src")  # inside a repository, from a subfolder: that repository's params.yaml
    assert main(["params", "--check"]) == 0 and "params.yaml is up to date" in capsys.readouterr().out


def _tree(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "argv",
    [
        ["manual-check", "score", "mc/labels.csv", "--output", "mc", "--rollout", "nowhere"],
        ["params", "--config-dir", str(REPO / "conf"), "--output", "mc"],
    ],
    ids=["manual-check score", "params"],
)
def test_a_file_output_naming_a_folder_deletes_nothing(argv, tmp_path, monkeypatch, capsys):
    """`--output <an export folder>` once wrote a file in the folder's place and deleted the folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mc").mkdir()
    (tmp_path / "mc" / "libero_10_0.mp4").write_bytes(b"\x00\x00\x00 ftyp")
    (tmp_path / "mc" / "labels.csv").write_text("video,episode,suite,correct_object\nlibero_10_0.mp4,0,libero_10,yes\n")
    before = _tree(tmp_path / "mc")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mc: is a folder, not a file" in err, err
    assert _tree(tmp_path / "mc") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc"]  # no temporary sibling left either


@pytest.mark.parametrize("kind", ["fifo", "device"])
@pytest.mark.parametrize(
    "argv",
    [
        ["manual-check", "score", "labels.csv", "--output", "node", "--rollout", "nowhere"],
        ["params", "--config-dir", str(REPO / "conf"), "--output", "node"],
    ],
    ids=["manual-check score", "params"],
)
def test_an_output_onto_a_fifo_or_device_is_refused_and_the_node_kept(argv, kind, tmp_path, monkeypatch, capsys):
    import os
    import stat

    monkeypatch.chdir(tmp_path)
    (tmp_path / "labels.csv").write_text("video,episode,suite,correct_object\na_0.mp4,0,libero_10,yes\n")
    if kind == "fifo":
        os.mkfifo(tmp_path / "node")
    else:  # `--output /dev/null`, through a symlink so that a failure could not replace the real node
        (tmp_path / "node").symlink_to("/dev/null")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "node: is a device, FIFO or socket, not a regular file: not replaced" in err
    mode = os.stat(tmp_path / "node").st_mode
    assert stat.S_ISFIFO(mode) if kind == "fifo" else stat.S_ISCHR(mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.csv", "node"]
