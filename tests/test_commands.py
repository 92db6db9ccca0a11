"""Every command is a typed request (issue 29): its flags and their help come from one declaration."""

from __future__ import annotations

import argparse

import pytest

from app import cli as app_cli
from conftest import bad_cli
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


# ---------------------------------------------------------------------------- commands the Makefile calls
# (the shipped generators' names, the primitives figure, a run stopped at a step: no inline python -c)
def test_generators_lists_the_shipped_ones_and_names_the_default(cli):
    from training.generators import DEFAULT_NAME, shipped_names

    r = cli("generators", "--names")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == shipped_names() and DEFAULT_NAME in r.stdout.split()
    assert cli("generators", "--default").stdout.strip() == DEFAULT_NAME
    import json

    rows = json.loads(cli("generators", "--json").stdout)
    assert [row["name"] for row in rows if row["default"]] == [DEFAULT_NAME]
    assert {row["family"] for row in rows} >= {"cwgan-gp", "surrogate"}
    assert "not allowed with" in cli("generators", "--names", "--default").stderr


def test_config_draws_the_primitives_figure(cli, tmp_path):
    r = cli("config", "--primitives", tmp_path / "p.png")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "must end in .png" in bad_cli(["config", "--primitives", tmp_path / "p.pdf"], tmp_path / "p.pdf")


def test_sensitivity_measures_a_dataset_and_a_generator(cli, data):
    assert "DATA.npz or --checkpoint: give at least one" in bad_cli(["sensitivity"])
    import json

    r = cli("sensitivity", data, "--checkpoint", "flow", "--n", 200, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    rows = out["sensitivity"][0]["rows"]
    shifts = [row["median_shift_cm"] for row in rows]
    assert len(rows) == 5 and shifts[-1] > shifts[0]  # more noise, a larger landing shift
    assert out["conditioning"][0]["checkpoint"] == "flow" and out["conditioning"][0]["condition_slope"] > 0.5


def test_train_until_a_step_counts_the_steps_already_saved(cli, data, tmp_path):
    run = tmp_path / "r"
    steps = lambda r: r.stdout.split()[2].split("/")[0]  # noqa: E731 ("flow flow-quick: 2/7 steps ...")
    args = ["train", "--data", data, "--out", run, "--config", "flow-quick", "--epochs", 5, "--quiet"]
    r = cli(*args, "--until-step", 2)
    assert r.returncode == 0 and steps(r) == "2", r.stderr
    r = cli(*args, "--until-step", 2, "--resume")
    assert r.returncode == 0 and steps(r) == "2", r.stderr  # already there: no further step
    r = cli(*args, "--until-step", 4, "--resume")
    assert r.returncode == 0 and steps(r) == "4", r.stderr
    assert "not allowed with" in cli(*args, "--until-step", 5, "--max-steps", 1).stderr


def test_a_field_error_names_flags_on_the_command_line_and_fields_elsewhere():
    from throwing.contract import FieldError

    e = FieldError("situations", "rooms: no file has a 'targets' key (give `targets`)")
    assert e.for_cli() == "--situations rooms: no file has a 'targets' key (give --targets)"
    assert str(e) == "situations rooms: no file has a 'targets' key (give `targets`)"
    e = FieldError("resume", ": run holds no checkpoint; start without `resume`")
    assert e.for_cli() == "--resume: run holds no checkpoint; start without --resume"
