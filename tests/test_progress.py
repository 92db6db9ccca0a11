"""Quiet logs: every progress bar goes through throwing.progress; logs get whole lines, rarely."""

import io
import re
from pathlib import Path

import pytest

from conftest import main_cli
from throwing import progress
from app.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent


def test_log_mode_writes_few_whole_lines(monkeypatch):
    f = io.StringIO()  # not a terminal
    bar = progress.bar(total=100_000, desc="work", unit="it", file=f)
    for i in range(100_000):
        bar.update(1)
        if i % 1000 == 0:  # a new postfix waits for the next line
            bar.set_postfix(i=i)
            bar.set_postfix_str(f"i={i}")
    bar.close()
    text = f.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    assert 1 <= len(lines) <= 3  # the start and the end: < LOG_INTERVAL s apart here
    assert "100000/100000" in lines[-1]


def test_log_mode_interval(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr("tqdm.std.time", lambda: clock[0])  # tqdm's timer
    f = io.StringIO()
    bar = progress.bar(total=1000, file=f)
    for _ in range(1000):
        clock[0] += 0.1  # 100 s in all: about one line every LOG_INTERVAL seconds
        bar.update(1)
    bar.close()
    n = len(f.getvalue().splitlines())
    assert 100 / progress.LOG_INTERVAL - 2 <= n <= 100 / progress.LOG_INTERVAL + 3


def test_quiet_prints_nothing():
    f = io.StringIO()
    bar = progress.bar(total=10, quiet=True, file=f)
    bar.update(10)
    bar.set_postfix(x=1)
    bar.close()
    assert f.getvalue() == ""


def test_every_bar_goes_through_the_helper():
    users = [p for d in ("throwing", "training", "search") for p in (ROOT / d).rglob("*.py")
             if re.search(r"^\s*(from tqdm|import tqdm)", p.read_text(), re.M)]
    assert [p.relative_to(ROOT).as_posix() for p in users] == ["throwing/progress.py"]


@pytest.mark.parametrize("command", ["data", "train", "coverage", "search-battery", "compare", "search"])
def test_quiet_flag_wherever_a_bar_appears(command):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert "--quiet" in sub.choices[command].format_help()


def test_data_log_is_short(tmp_path):
    out = tmp_path / "d.npz"
    proc = main_cli("data", "--size", "48", "--bins", "4", "--seed", "1", "--out", out, check=0)  # not a terminal
    assert "\r" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("dataset")]
    assert 1 <= len(lines) <= 3 and "48/48" in lines[-1]
    quiet = main_cli("data", "--size", "48", "--bins", "4", "--seed", "1", "--out", tmp_path / "q.npz", "--quiet",
                     check=0)
    assert quiet.stderr == ""
