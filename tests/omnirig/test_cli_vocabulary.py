"""One vocabulary across rigsim, omnids and omnibench (docs/cli.md): every parser and subcommand is walked.

Checked: each concept has one public spelling (the old ones parse as hidden, deprecated aliases to the same
dest), every subcommand has a description, every option with a default states it as `(default: ...)`, no
`[X]`-style defaults, `--frames` is always a frame list (never a count) and every `--scale` says its default
and why.
"""

from __future__ import annotations

import argparse
import re

import pytest

import omnicore.cli
from omnicore.cli import add_deprecated_alias, deprecated_aliases
from omnirig.cli import omnibench, omnids, rigsim

# Old spelling -> the one public spelling of the concept (docs/cli.md, "One name per concept").
FORBIDDEN_PUBLIC = {
    "--dataset": "--data",
    "--render-jobs": "--jobs",
    "--workers": "--jobs",
    "--address": "--ray-address",
    "--quiet": "--no-progress",
}

# (command, old, new): the hidden aliases kept for a release.
EXPECTED_ALIASES = {
    ("omnibench score", "--dataset", "--data"),
    ("omnibench score", "--workers", "--jobs"),
    ("omnibench score", "--quiet", "--no-progress"),
    ("omnibench report", "--dataset", "--data"),
    ("omnibench history", "--dataset", "--data"),
    ("omnibench regions", "--dataset", "--data"),
    ("omnibench robustness", "--dataset", "--data"),
    ("omnibench robustness", "--render-jobs", "--jobs"),
    ("omnids demo", "--frames", "--num-frames"),
    ("omnids demo", "--quiet", "--no-progress"),
    ("rigsim render", "--address", "--ray-address"),
    ("rigsim study", "--address", "--ray-address"),
}

BRACKET_DEFAULT = re.compile(r"(?:^|\s)\[[^\]]*\](?=$|[\s;,.)])")


def _roots() -> list[tuple[str, argparse.ArgumentParser]]:
    return [("rigsim", rigsim.build_parser()), ("omnids", omnids._parser()), ("omnibench", omnibench.build_parser())]


def _walk(name: str, parser: argparse.ArgumentParser):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _walk(f"{name} {sub_name}", sub)


def _commands() -> dict[str, argparse.ArgumentParser]:
    return {name: p for root_name, root in _roots() for name, p in _walk(root_name, root)}


def _public_options(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.option_strings:
            yield action


COMMANDS = _commands()


def test_the_walk_reaches_every_command():
    # a guard that the walk itself works: the nested `rigsim rig import` and the workflow subcommands
    for name in ("rigsim render", "rigsim rig import", "rigsim study", "omnids demo", "omnibench robustness"):
        assert name in COMMANDS


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_one_public_spelling_per_concept(name):
    public = {s for a in _public_options(COMMANDS[name]) for s in a.option_strings}
    used = sorted(public & set(FORBIDDEN_PUBLIC))
    assert not used, f"{name}: {used} are old spellings; the public ones are {[FORBIDDEN_PUBLIC[u] for u in used]}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_a_description(name):
    assert (COMMANDS[name].description or "").strip(), f"{name} has no description"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_defaults_are_stated_one_way(name):
    for action in _public_options(COMMANDS[name]):
        help_text = action.help or ""
        assert not BRACKET_DEFAULT.search(help_text), f"{name} {action.option_strings}: [X] default in {help_text!r}"
        default = action.default
        if default is None or default is False or default == argparse.SUPPRESS or default in ([], ""):
            continue
        assert "(default: " in help_text, f"{name} {action.option_strings} (default {default!r}): {help_text!r}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_frames_is_always_a_list_and_scale_says_why(name):
    for action in _public_options(COMMANDS[name]):
        if "--frames" in action.option_strings:
            assert action.type is not int, f"{name} --frames is a count; a count is --num-frames"
        if "--scale" in action.option_strings:
            # "(default: X, why)": the defaults differ per command (1.0 / 0.5 / 0.25), each help says why
            m = re.search(r"\(default: ([^,)]+), [^)]+\)", action.help % {"default": action.default})
            assert m and float(m.group(1)) == action.default, f"{name} --scale: {action.help!r}"


def _registered_aliases() -> set[tuple[str, str, str]]:
    return {(name, old, new) for name, p in COMMANDS.items() for old, new in deprecated_aliases(p).items()}


def test_the_deprecated_aliases_are_registered_and_hidden():
    assert _registered_aliases() == EXPECTED_ALIASES
    for name, old, _new in EXPECTED_ALIASES:
        help_text = COMMANDS[name].format_help()
        assert not re.search(rf"(?<![\w-]){re.escape(old)}(?![\w-])", help_text), f"{name} --help shows {old}"


def _parse_optional(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse `argv` with the parser's required options and groups relaxed (the tests give one option)."""
    for action in parser._actions:
        action.required = False
    for group in parser._mutually_exclusive_groups:
        group.required = False
    return parser.parse_args(argv)


@pytest.mark.parametrize("name, old, new", sorted(EXPECTED_ALIASES))
def test_an_old_spelling_parses_to_the_same_dest(name, old, new, monkeypatch, capsys):
    monkeypatch.setattr(omnicore.cli, "_WARNED_ALIASES", set())
    parser = _commands()[name]  # a fresh parser: _parse_optional relaxes it
    action = parser._option_string_actions[new]
    value = [] if action.nargs == 0 else ["3"]
    with_new = _parse_optional(parser, [new, *value])
    with_old = _parse_optional(parser, [old, *value])
    assert getattr(with_old, action.dest) == getattr(with_new, action.dest) != action.default
    assert vars(with_old) == vars(with_new)
    err = capsys.readouterr().err
    assert err.count(f"{old} is deprecated, use {new}") == 1


def test_a_required_option_is_satisfied_by_its_alias_and_warns_once(monkeypatch, capsys):
    monkeypatch.setattr(omnicore.cli, "_WARNED_ALIASES", set())
    parser = omnibench.build_parser()
    argv = ["score", "--dataset", "D", "--pred", "P", "--out", "r.json", "--quiet"]
    a = parser.parse_args(argv)
    assert (a.dataset, a.quiet) == ("D", True)
    parser.parse_args(argv)
    err = capsys.readouterr().err
    assert err.count("--dataset is deprecated, use --data") == 1 and err.count("--quiet is deprecated") == 1
    assert parser.parse_args(["score", "--data", "D", "--pred", "P", "--out", "r.json"]).dataset == "D"


def test_an_alias_needs_an_existing_option_and_a_free_spelling():
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("--data")
    p.add_argument("--other")
    with pytest.raises(ValueError, match="no option --nope"):
        add_deprecated_alias(p, "--dataset", "--nope")
    with pytest.raises(ValueError, match="--other is already an option"):
        add_deprecated_alias(p, "--other", "--data")
