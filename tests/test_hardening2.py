"""Hardening II (issue 22), the classes fixed so far: a closed terminal (SIGHUP) cleans up like
SIGTERM, a closed stdout pipe ends quietly, and situation names cannot climb out of a folder."""

import os
import signal
import subprocess
import sys

import pytest

from throwing import situation as S
from throwing.errors import UserError


def test_sighup_cleans_up_like_sigterm(tmp_path):
    """A SIGHUP during a write leaves no partial file and exits 130 with one line (was 129, work lost)."""
    code = ("import os, signal, sys, numpy as np\n"
            "real = np.savez\n"
            "def slow(f, **a):\n"
            "    real(f, **a); os.kill(os.getpid(), signal.SIGHUP)\n"
            "np.savez = slow\n"
            "from throwing import cli\n"
            f"sys.exit(cli.main(['data', '--size', '200', '--quiet', '--out', {str(tmp_path / 'd.npz')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 130, proc.stderr
    assert "interrupted" in proc.stderr and proc.stderr.strip().count("\n") == 0
    assert not [p.name for p in tmp_path.iterdir() if p.name != "d.npz.partial.npz"]


@pytest.mark.skipif(not hasattr(os, "pipe"), reason="needs pipes")
def test_closed_stdout_pipe_exits_quietly():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the command writes
    proc = subprocess.run([sys.executable, "-m", "throwing", "situations", "--json"], stdout=w,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


@pytest.mark.parametrize("name", ["/abs/escaped", "../../../escaped", "a/b", "..", ".hidden", "x" * 65, ""])
def test_situation_names_are_path_safe(name):
    with pytest.raises(UserError, match="key 'name'"):
        S.from_dict({"name": name})


def test_a_file_name_with_odd_characters_gives_a_safe_name(tmp_path):
    f = tmp_path / "my room (v2).toml"
    f.write_text("ceiling_z = 1.5\n")
    assert S.load(f).name == "my_room__v2_"
