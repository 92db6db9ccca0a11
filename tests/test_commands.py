"""Every command is a typed request (issue 29): its flags and their help come from one declaration."""

from __future__ import annotations

import argparse

import pytest

from app import cli as app_cli
from app.commands import _shown
from throwing.contract import flag_of


def _leaves(parser, path=()):
    """(command path, parser) of every runnable parser under `parser` (commands and their actions)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, child in subs[0].choices.items():
        yield from _leaves(child, path + (name,))


def _expected_help(p, default, override):
    doc = override if override is not None else p.doc
    if p.kind == "bool":
        return doc
    shown = "" if default is None or default == [] or default == () else f" (default {_shown(default)})"
    return doc + shown


@pytest.fixture(scope="module")
def leaves():
    return list(_leaves(app_cli.build_parser()))


def test_every_command_is_declared_by_a_request(leaves):
    assert len(leaves) >= len(app_cli.COMMANDS)
    missing = [" ".join(path) for path, p in leaves if p.get_default("request_class") is None]
    assert not missing, f"commands with flags declared by hand: {missing}"


def test_every_flag_and_its_help_come_from_the_request(leaves):
    for path, parser in leaves:
        cls = parser.get_default("request_class")
        if cls is None:
            continue
        overrides = parser.get_default("help_overrides") or {}
        actions = {a.dest: a for a in parser._actions if a.dest not in ("help", "json")}
        fields = {name: (p, d) for name, (p, d) in cls.params().items() if p.cli and name != "json"}
        assert set(actions) == set(fields), path
        for name, (p, default) in fields.items():
            a = actions[name]
            assert a.help == _expected_help(p, default, overrides.get(name)), (path, name)
            if not p.positional and p.kind != "bool":
                assert flag_of(name, p) in a.option_strings, (path, name)
            if p.kind == "choice":
                assert tuple(a.choices) == tuple(p.choices), (path, name)


def test_numbers_on_the_command_line_are_ascii_and_bounded():
    """Other scripts' digits are not numbers here ('١' ran as 1), and the service's and load's times have
    an upper bound (a time limit of 1e23 s switched the hang detection off)."""
    from conftest import bad_cli

    assert "must be an integer, got" in bad_cli(["sweep", "--n", "\u0661"])
    assert "must be a number, got" in bad_cli(["evaluate", "--temperature", "\u0661.5"])
    assert "must be <= 3600" in bad_cli(["serve", "--time-limit", "1e23"])
    assert "must be <= 3600" in bad_cli(["serve", "--client-timeout", "1e23"])
    assert "must be <= 86400" in bad_cli(["load", "--max-seconds", "1e23"])
