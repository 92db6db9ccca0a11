"""search.robot: the correction loop and the report tables (the full run is `make robot-experiments`)."""

import numpy as np

from search import robot as sr
from throwing import analytic, samplers


def test_correction_reaims_onto_a_moved_target():
    th, w = samplers.sample_valid(8, seed=2)
    x = analytic.simulate(th, w)["landing_x"]
    i = int(np.argmin(np.abs(x - 1.0)))
    # The target lies 6 cm beyond where the motion lands: the first trial must miss.
    row = {"no": 1, "target": float(x[i]) + 0.06, "theta_init": th[i].tolist(), "weights": w[i].tolist()}
    c = sr.correct(row, progress=lambda s: None)
    assert c["observed"][0] is not None and abs(c["observed"][0] - row["target"]) > sr.TOLERANCE
    assert c["trials"] is not None and 2 <= c["trials"] <= sr.MAX_TRIALS
    assert abs(c["observed"][-1] - row["target"]) <= sr.TOLERANCE
    assert c["final_aim"] > row["target"] - 0.1 and c["motion_change"] > 0
    text = sr.correction_table([c])
    assert f"| 1 | {100 * row['target']:.1f} | {c['trials']} |" in text


def test_robot_experiments_checks_every_path_before_any_work(tmp_path):
    """Its measurement, OUT_DIR, the report and the report's figures folder, before the minutes of work:
    one line each, nothing written (it overwrote the measurement with its report, took any JSON and
    failed after the work, raised tracebacks for a file as OUT_DIR and hung on a FIFO)."""
    import os

    from conftest import bad_cli
    from throwing import robot, samplers

    th, w = samplers.sample_valid(3, seed=1)
    good = tmp_path / "robot.json"
    from throwing.fileio import json_text

    good.write_text(json_text(robot.measure(th, w)))
    kept = good.read_bytes()
    (tmp_path / "other.json").write_text('{"a": 1}')
    (tmp_path / "afile").write_text("x")
    os.mkfifo(tmp_path / "fifo.json")
    out = tmp_path / "re"
    cases = [(["--measure", tmp_path / "other.json"], "is not the robot.json of 'throwing robot'"),
             (["--measure", tmp_path / "fifo.json"], "is not a regular file"),
             (["--measure", good, "--report", good], "is also an input"),
             (["--measure", good, "--out-dir", tmp_path / "afile"], "exists and is not a directory"),
             # the report onto one of OUT_DIR's own files (it replaced robot_experiments.json, exit 0)
             (["--measure", good, "--report", out / "robot_experiments.json"], "is one of the files --out-dir gets")]
    for args, words in cases:
        argv = ["robot-experiments", "--out-dir", out, *args]
        if "--out-dir" in args[2:]:
            argv = ["robot-experiments", *args]
        assert words in bad_cli(argv, out)
    assert good.read_bytes() == kept
    # a report's figures folder with a link in it: refused, the file the link names untouched
    (tmp_path / "rep" / "figures_robot").mkdir(parents=True)
    (tmp_path / "rep" / "figures_robot" / "robot.png").symlink_to(tmp_path / "afile")
    assert "is a symbolic link" in bad_cli(["robot-experiments", "--out-dir", out, "--measure", good,
                                            "--report", tmp_path / "rep" / "R.md"], out)
    assert (tmp_path / "afile").read_text() == "x"


def test_robot_experiments_writes_all_its_files_or_none(tmp_path, monkeypatch):
    """A full disk left replaced motions beside old tables (and a new OUT_DIR holding two files)."""
    import pytest

    from throwing.errors import UserError, WriteError

    row = {"no": 1, "target": 1.0, "theta_init": [0.1, 0.2, 0.3], "weights": [[0.0] * 10] * 3}
    monkeypatch.setattr("training.generators.load_generator", lambda c: type("G", (), {"name": "g", "checkpoint": "g"})())
    for name, value in (("generated_rows", lambda g: [row, row]), ("searched_rows", lambda g, p: ([row], None)),
                        ("measure_rows", lambda rows, p: rows), ("correct", lambda r, s, p: {}),
                        ("summary_numbers", lambda a, b: {})):
        monkeypatch.setattr(sr, name, value)

    def full(*a, **k):
        raise WriteError("cannot write table3_row2.png: No space left on device")

    monkeypatch.setattr(sr, "render_sheet", full)
    with pytest.raises(UserError, match="No space left"):
        sr.run(tmp_path / "new", progress=lambda s: None)
    assert not (tmp_path / "new").exists()
    old = tmp_path / "old"
    old.mkdir()
    for name in sr.OUT_FILES:
        (old / name).write_text("OLD")
    with pytest.raises(UserError, match="No space left"):
        sr.run(old, progress=lambda s: None)
    assert all((old / name).read_text() == "OLD" for name in sr.OUT_FILES)
