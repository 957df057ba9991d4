"""Every command written in the README and ``docs/`` still parses: the numbers there cite commands, and a
renamed or removed option would leave a reader with a command that fails at once.

Each command line of a fenced block that runs ``paint-rl``, ``python train.py``, a bench or a script
is split as a shell would and checked without doing any work: a ``paint-rl`` command by its parser,
``paint-rl train`` / ``python train.py`` by composing its Hydra overrides (every value of a sweep
once), a bench or script by its ``main()`` up to its ``parse_args`` (checks a bench makes after
parsing are not run). Placeholders are filled in (``$S`` -> ``0``, ``[--images PAINTINGS]`` ->
``--images PAINTINGS``, ``<run>`` -> a word); lines that elide arguments with ``...`` and
transcripts (``$ ``) are left out.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shlex
import sys
from pathlib import Path

import pytest

from tests.extras import needs

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RUNS = re.compile(r"^(?:[A-Z_]+=\S*\s+)*(?:\.venv/bin/)?(?:paint-rl|python)\s")
SEPARATORS = {"&&", "||", ";", "|", "&"}


def fenced_lines(text: str):
    """``(line number, line)`` of every line inside a fenced block, continuation lines joined."""
    lines = text.splitlines()
    inside, i = False, 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("```"):
            inside = not inside
        elif inside:
            start = i
            while line.endswith("\\") and i + 1 < len(lines):
                i += 1
                line = line[:-1] + " " + lines[i].strip()
            yield start + 1, line
        i += 1


def fill_placeholders(line: str) -> str:
    line = re.sub(r"\$\{?[A-Za-z_]\w*\}?", "0", line)  # a shell loop's variable
    line = re.sub(r"\[(--[^\]]+)\]", r"\1", line)  # an optional part, written [--images PAINTINGS]
    return re.sub(r"<[^<>]+>", "PLACEHOLDER", line)  # <run>, <previous policy.pt>


def commands(line: str) -> list[list[str]]:
    """The argument lists of the commands in a shell line, without redirections and variables set."""
    argvs, argv = [], []
    for word in shlex.split(line, comments=True):
        if word in SEPARATORS:
            argvs.append(argv)
            argv = []
        else:
            argv.append(word)
    argvs.append(argv)
    out = []
    for words in argvs:
        argv, redirected = [], False
        for word in words:
            if redirected:  # the file of a "> FILE"
                redirected = False
            elif re.fullmatch(r"\d?>>?", word):
                redirected = True
            elif not re.match(r"\d?>", word):  # ">FILE", "2>&1"
                argv.append(word)
        while argv and re.match(r"^[A-Z_]+=", argv[0]):
            argv.pop(0)
        if argv:
            argv[0] = argv[0].removeprefix(".venv/bin/")
            if argv[:3] == ["python", "-m", "paint_rl.cli"]:
                argv = ["paint-rl", *argv[3:]]
            out.append(argv)
    return out


def kind(argv: list[str]) -> str | None:
    if argv[0] == "paint-rl" and len(argv) > 1:
        return "hydra" if argv[1] == "train" else None if argv[1].startswith("-") else "cli"
    if argv[0] == "python" and len(argv) > 1:
        if argv[1] == "train.py":
            return "hydra"
        if re.fullmatch(r"(bench|scripts)/\w+\.py", argv[1]):
            return "script"
    return None


def documented_commands():
    for path in DOCS:
        for lineno, line in fenced_lines(path.read_text()):
            if line.startswith("$ ") or not RUNS.match(line) or re.search(r"(^|\s)\.\.\.(\s|$)", line):
                continue
            for argv in commands(fill_placeholders(line)):
                what = kind(argv)
                if what is None:
                    continue
                marks = []
                if what == "hydra" and any(w.startswith("hydra/launcher=") for w in argv):
                    marks.append(needs("hydra_plugins.hydra_joblib_launcher", "launchers"))
                    marks.append(needs("hydra_plugins.hydra_submitit_launcher", "launchers"))
                name = f"{path.relative_to(ROOT)}:{lineno}:{argv[1]}"
                yield pytest.param(what, argv, id=name, marks=marks)


CASES = list(documented_commands())


class Parsed(Exception):
    """Raised in place of running a command once its arguments have parsed."""


@pytest.fixture
def stop_after_parsing(monkeypatch):
    parse = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        parse(self, args, namespace)
        raise Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)


def parses(run, capsys) -> None:
    try:
        run()
    except Parsed:
        return
    except SystemExit as exc:
        pytest.fail(f"exit {exc.code}: {capsys.readouterr().err.strip()}")
    pytest.fail("the command never parsed its arguments")


def _script_main(relative: str):
    spec = importlib.util.spec_from_file_location(f"_documented_{Path(relative).stem}", ROOT / relative)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def _compose(overrides: list[str]) -> None:
    """Compose the training config under ``overrides`` (flags dropped), each sweep value once."""
    from hydra import compose, initialize_config_module
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from paint_rl.train.config import register_configs

    words = [w for w in overrides if not w.startswith("-")]
    if "--cfg" in overrides or "-c" in overrides:
        words = [w for w in words if w not in ("job", "hydra", "all")]
    parsed = OverridesParser.create().parse_overrides(words)
    sweeps = {i: list(o.sweep_string_iterator()) for i, o in enumerate(parsed) if o.is_sweep_override()}
    first = [
        f"{o.get_key_element()}={sweeps[i][0]}" if i in sweeps else o.input_line for i, o in enumerate(parsed)
    ]
    variants = [first]
    for i, values in sweeps.items():
        for value in values[1:]:
            variants.append([*first[:i], f"{parsed[i].get_key_element()}={value}", *first[i + 1 :]])
    register_configs()
    with initialize_config_module("paint_rl.conf", version_base="1.3"):
        for variant in variants:
            compose("config", overrides=variant, return_hydra_config=True)


def test_the_docs_have_commands_of_every_kind():
    kinds = {what for what, _ in (case.values for case in CASES)}
    assert kinds == {"cli", "hydra", "script"}
    assert len(CASES) > 200


@pytest.mark.parametrize(("what", "argv"), CASES)
def test_documented_command_parses(what, argv, stop_after_parsing, capsys, monkeypatch):
    if what == "cli":
        from paint_rl.cli import build_parser

        parses(lambda: build_parser(argv[1]).parse_args(argv[1:]), capsys)
    elif what == "script":
        monkeypatch.syspath_prepend(str(ROOT / Path(argv[1]).parent))  # as the benches run: _report
        monkeypatch.setattr(sys, "argv", argv[1:])
        parses(_script_main(argv[1]), capsys)
    else:
        _compose(argv[2:])


def test_a_stale_command_is_caught(stop_after_parsing, capsys):
    """The checks fail on what a renamed option or key leaves behind."""
    from hydra.errors import ConfigCompositionException

    from paint_rl.cli import build_parser

    with pytest.raises(pytest.fail.Exception, match="unrecognized arguments: --no-such-option"):
        parses(lambda: build_parser("paint").parse_args(["paint", "--no-such-option"]), capsys)
    with pytest.raises(ConfigCompositionException):
        _compose(["algo=ppo", "algo.lrr=1"])
    with pytest.raises(ConfigCompositionException):
        _compose(["-m", "algo=ppo,no_such_algo"])
    assert commands(
        fill_placeholders("OMP_NUM_THREADS=1 .venv/bin/paint-rl paint a.jpg --seed $S > log 2>&1")
    ) == [["paint-rl", "paint", "a.jpg", "--seed", "0"]]
