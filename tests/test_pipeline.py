"""Smoke runs of the whole-pipeline commands: demo (dry run), report, bench (quick)."""

import json

from conftest import main_cli


def test_demo_dry_run_lists_the_steps(tmp_path):
    out = main_cli("demo", "--dry-run", "--out-dir", tmp_path / "demo", check=0).stdout
    for step in ("search --situation l1", "search --situation l2", "render", "compare"):
        assert step in out


def test_report_marks_missing_stages(tmp_path):
    rep = tmp_path / "reports" / "REPORT.md"
    main_cli("report", "--inputs", tmp_path / "nothing", "--out", rep, "--data", tmp_path / "none.npz", check=0)
    text = rep.read_text()
    assert "# throwing-cgan: reproduction report" in text
    assert "not run" in text and (tmp_path / "reports" / "figures").is_dir()


def test_report_uses_stage_outputs(tmp_path):
    inputs = tmp_path / "in"
    (inputs / "compare").mkdir(parents=True)
    cmp = {"n": 10, "released_both": 1.0, "landing_abs_diff_median": 0.004, "landing_abs_diff_p90": 0.01,
           "landing_abs_diff_max": 0.02, "release_time_diff_median": -0.0025, "track_rms_max": [1e-6, 2e-6, 3e-6]}
    (inputs / "compare" / "compare.json").write_text(json.dumps(cmp))
    rep = tmp_path / "REPORT.md"
    main_cli("report", "--inputs", inputs, "--out", rep, "--data", tmp_path / "none.npz", check=0)
    text = rep.read_text()
    assert "median 0.40 cm, p90 1.00 cm" in text


def test_bench_quick_reports_ratios(tmp_path):
    """`bench --quick` of the simulators' groups, each row a rate beside its baseline; an unknown
    group is one line. Left out to keep the suite short: the service's row (the load command's,
    tested with it), the cold commands' (fresh processes) and the planner's (about 40 s even on 3
    rooms: `make bench` runs it)."""
    out = tmp_path / "bench.json"
    main_cli("bench", "--quick", "--only", "analytic,screen,mujoco", "--out", out, check=0)
    rows = json.loads(out.read_text())["rows"]
    names = {r["name"] for r in rows}
    assert {"analytic simulate", "dataset screening", "MuJoCo simulate"} <= names
    assert not any(n.startswith(("cold", "service")) for n in names)
    for r in rows:
        if "error" not in r:
            assert r["rate"] > 0 and r["baseline"] > 0 and r["ratio"] > 0
    proc = main_cli("bench", "--only", "analytic,bogus")
    assert proc.returncode == 2 and "--only" in proc.stderr and "bogus" in proc.stderr


def test_bad_inputs_across_commands(tmp_path):
    out = tmp_path / "x.npz"
    for args in (("data", "--size", "10", "--seed", "-1", "--out", out),
                 ("generate", "--n", "3", "--target", "1.0", "--seed", "-2", "--out", out),
                 ("search", "--situation", "l1", "--target", "1.0", "--max-evaluations", "0", "--out", out)):
        proc = main_cli(*args)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("floor_min_height = nan\n")
    proc = main_cli("search", "--situation", bad, "--target", "1.0", "--out", out)
    assert proc.returncode == 2 and "finite" in proc.stderr and not out.exists()
    afile = tmp_path / "afile"
    afile.write_text("")
    proc = main_cli("demo", "--out-dir", afile)
    assert proc.returncode == 2 and "not a directory" in proc.stderr


def test_gif_plays_in_real_time(tmp_path):
    from PIL import Image

    motions = tmp_path / "m.npz"
    main_cli("generate", "--n", "1", "--target", "1.0", "--out", motions, check=0)
    gif = tmp_path / "t.gif"
    main_cli("render", motions, "--backend", "analytic", "--out", gif, check=0)
    from throwing.render import FPS

    with Image.open(gif) as im:
        assert im.n_frames > 10 and im.info["duration"] == round(1000 / FPS)
