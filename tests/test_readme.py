"""The README's Python examples run as tests: each ```python block is executed and its
trailing '# ...' lines are compared with what the block printed."""

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example(block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    lines = block.rstrip("\n").split("\n")
    expected = []
    while lines and lines[-1].startswith("# "):
        expected.insert(0, lines.pop()[2:])
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile("\n".join(lines), str(README), "exec"), {"__name__": "__readme__"})
    if expected:
        assert out.getvalue().strip().split("\n")[-len(expected):] == expected


def test_readme_has_examples():
    assert BLOCKS
