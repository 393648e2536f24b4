"""Every pipeline command the README and ``docs/*.md`` give in a shell block still works with today's code:
``dvc exp run -S ...`` overrides compose and validate as the stages will load them (``kw params``), ``kw ...``
lines parse with the CLI's own parser, and ``make`` targets exist. Placeholders (``/abs/path``, ``FILE``,
``[key=value ...]``) are what a reader replaces; the README's LeRobot example is also run as written, at smoke
size, by tests/e2e/test_lerobot_source.py."""

from __future__ import annotations

import re
import shlex

import pytest

from documented import REPO, commands, set_overrides
from kw.tools.cli import build_parser
from kw.tools.params import compose_params, validate

PLACEHOLDERS = {"[key=value ...]": "keyframe_ratio=0.2", "FILE": "data/prepared/train.h5", "...": "a task"}

EXP_RUNS = commands("dvc", ("exp", "run"))
KW_LINES = commands("kw")
MAKE_LINES = commands("make")


def test_the_pages_give_commands():
    assert len(EXP_RUNS) >= 8 and len(KW_LINES) >= 6 and len(MAKE_LINES) >= 5
    assert any("data.source=lerobot" in words for _, words in EXP_RUNS)


@pytest.mark.parametrize("page, words", EXP_RUNS, ids=[" ".join(w[3:])[:60] for _, w in EXP_RUNS])
def test_each_documented_experiment_composes_and_validates(page, words, tmp_path):
    # a reader's own data root stands where the page writes /abs/path...; it must exist (the params check)
    overrides = [re.sub(r"=/abs/path\S*$", f"={tmp_path}", o) for o in set_overrides(words)]
    params = validate(compose_params(overrides, REPO / "conf"), f"{page}: {shlex.join(words)}")
    for override in overrides:  # the value reached the composed params (not dropped by a profile's @package)
        key, _, value = override.partition("=")
        if not (REPO / "conf" / key).is_dir() and not value.startswith(("[", "/")):  # a group picks a file
            section, *rest = key.split(".")
            node = getattr(params, section)
            for part in rest:
                node = getattr(node, part)
            assert str(node) == value, (page, key, node)


@pytest.mark.parametrize("page, words", KW_LINES, ids=[" ".join(w[1:3]) for _, w in KW_LINES])
def test_each_documented_kw_line_parses(page, words):
    argv = [PLACEHOLDERS.get(w, w) for w in words[1:]]
    if argv == ["--help"]:
        return  # argparse exits after printing; the parser itself is built at collection
    try:
        build_parser().parse_args(argv)
    except SystemExit as exit_:
        pytest.fail(f"{page}: {shlex.join(words)}: the CLI refuses it (exit {exit_.code})")
    if argv[0] == "paper":  # its -S overrides go to every variant's dvc exp run
        validate(compose_params(set_overrides(words), REPO / "conf"), f"{page}: {shlex.join(words)}")


@pytest.mark.parametrize("page, words", MAKE_LINES, ids=[" ".join(w[1:2]) for _, w in MAKE_LINES])
def test_each_documented_make_target_exists(page, words):
    makefile = (REPO / "Makefile").read_text()
    targets = [w for w in words[1:] if "=" not in w]
    for target in targets:
        assert re.search(rf"^{re.escape(target)}:", makefile, flags=re.M), (page, target)


def test_a_stale_override_is_caught():
    """The check above can fail: a key the params do not have is refused in composition."""
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="keyframes.no_such_key"):
        validate(compose_params(["keyframes.no_such_key=1"], REPO / "conf"))
