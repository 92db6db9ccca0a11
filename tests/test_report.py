"""The report's generator sections (coverage battery, search battery, comparison) from hand-written inputs."""

import json

from app import report

DEFS = {"dataset share": "share of the reference throws landing within 0.03 m of the target whose situation "
                         "objective is exactly 0; witnesses: their count",
        "generator share": "share of n motions G(z, target) that are valid, on target and have objective 0",
        "ratio": "generator share / dataset share", "prdc": "precision, recall, density, coverage with k = 5"}


def _gen(name, family, refine, covered, missed, median, lo, bins):
    return {"name": name, "family": family, "refine_steps": refine, "latent_dim": 8,
            "summary": {"cells_with_data": 2, "cells_covered": covered, "cells_missed": missed,
                        "median_ratio": median, "min_ratio": lo, "on_target_mean": 0.9},
            "prdc": [{"bin": [0.8 + 0.1 * i, 0.9 + 0.1 * i], "m": 100, "precision": p, "recall": r,
                      "density": d, "coverage": c} for i, (p, r, d, c) in enumerate(bins)]}


def _inputs(tmp_path):
    """Inputs with two cells and two generators: the shipped `default` and a run folder `run-x`
    (with its own evaluation.json and losses.csv; a run folder comes before the shipped generators)."""
    run = tmp_path / "run-x"
    run.mkdir()
    (run / "evaluation.json").write_text(json.dumps(
        {"config": "flowy", "mean_error_pct": 2.5, "mean_error_cm": 2.75, "valid_fraction": 0.9, "drop_fraction": 0}))
    (run / "losses.csv").write_text("step,loss,seconds\n1,0.5,10.0\n2,0.4,754.0\n")
    other = str(run / "generator.pt")
    cell = lambda c, near, wit, share, gens: {"cell": c, "dataset": {"near": near, "witnesses": wit, "share": share},
                                              "generators": {k: {"n": 1000, "on_target": 900, "satisfying": 1,
                                                                 "share": s, "ratio": r} for k, (s, r) in gens.items()}}
    cov = {"data": "out/data_heldout.npz", "n_reference": 5000, "window": 0.03, "n": 1000, "seed": 0,
           "ratio_goal": 0.5, "definitions": DEFS,
           "cells": [cell("l1@1.00", 2000, 50, 0.025, {"default": (0.1, 4.0), other: (0.0125, 0.5)}),
                     cell("l2@0.90", 1000, 10, 0.01, {"default": (0.0, 0.0), other: (0.002, 0.2)})],
           "generators": {"default": _gen("default", "cwgan-gp", 0, 1, 1, 2.0, 0.0, [(1.0, 0.1, 2.0, 0.8),
                                                                                     (0.8, 0.3, 1.0, 0.6)]),
                          other: _gen(other, "flow", 0, 1, 0, 0.35, 0.2, [(0.9, 0.5, 1.0, 0.9)])}}
    inputs = tmp_path / "in"
    (inputs / "coverage").mkdir(parents=True)
    (inputs / "coverage" / "coverage.json").write_text(json.dumps(cov))
    (inputs / "search_battery").mkdir()
    row = lambda c, solved, s: {"cell": c, "solved": solved, "runs": 20, "seconds_median": s, "seconds_p90": s,
                                "evaluations_median": 64, "landing_error_median_cm": 0.1}
    for fname, name, family, cells in (
            ("default.json", "default", "cwgan-gp", [row("l1@1.00", 20, 0.012), row("l2@0.90", 0, None)]),
            ("run-x.json", other, "flow", [row("l1@1.00", 20, 0.5), row("l2@0.90", 3, 2.5)])):
        (inputs / "search_battery" / fname).write_text(json.dumps(
            {"generator": name, "family": family, "refine_steps": 0, "seeds": 20, "cells": cells,
             "all_solved": False, "definition": "throwing search with no other flag"}))
    return inputs


def _section(text, title):
    return text.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_report_generator_sections(tmp_path, monkeypatch):
    monkeypatch.setattr("training.generators.DEFAULT_NAME", "default")  # the top table's generator
    inputs = _inputs(tmp_path)
    (inputs / "search_battery" / "broken.json").write_text("{not json")
    text = report.build(inputs, tmp_path / "REPORT.md", data=None).read_text()

    cov = _section(text, "Generators: coverage battery")
    assert "| cell | dataset share | witnesses / near | run-x: share / ratio | default: share / ratio |" in cov
    assert "| `l1@1.00` | 2.50 % | 50 / 2,000 | 1.25 % / **0.50** | 10.0 % / **4.00** |" in cov
    assert "| `l2@0.90` | 1.00 % | 10 / 1,000 | 0.20 % / 0.20 | 0 % / 0 ✗ |" in cov
    # per generator: covered / with data, none, median, min, on target, prdc means over the bins
    assert "| `default` | cwgan-gp | 0 | 1 / 2 | 1 | 2.00 | 0.00 | 90.0 % | 0.900 | 0.200 | 1.500 | 0.700 |" in cov
    assert "| `run-x` | flow | 0 | 1 / 2 | 0 | 0.35 | 0.20 | 90.0 % | 0.900 | 0.500 | 1.000 | 0.900 |" in cov
    assert "throwing coverage --checkpoint " in cov and "--checkpoint default --data" in cov and "objective is exactly 0" in cov
    assert "figure coverage.png not produced" in cov  # no coverage.png among the inputs

    bat = _section(text, "Latent search on the battery")
    assert "| cell | run-x: solved, median s | default: solved, median s |" in bat
    assert "| `l1@1.00` | 20/20, 0.5 s | 20/20, 0.012 s |" in bat
    assert "| `l2@0.90` | 3/20 ✗, 2.5 s | 0/20 ✗, - |" in bat
    assert "- `default` (cwgan-gp, refine steps 0, 20 seeds; `default.json`): all solved: **no** " \
           "(1/2 cells, 20/40 runs); largest median 0.012 s (`l1@1.00`)." in bat
    assert "largest median 2.5 s (`l2@0.90`)" in bat
    assert "search_battery/broken.json" in text

    comp = _section(text, "Generator comparison")
    assert "| `run-x` | flow | flowy | 2.50 % (2.75 cm) | 90.0 % | 12.6 min | 1 / 2 | 0.35 | 0.500 | 1 / 2 | 1.5 s |" in comp
    assert "| `default` | cwgan-gp |" in comp and "| 1 / 2 | 2.00 | 0.200 | 1 / 2 | 0.012 s |" in comp

    top = _section(text, "Paper vs this project")
    assert "| latent search on the coverage battery (2 cells x 20 seeds) | - | `default`: 1/2 cells solved in every " \
           "seed (20/40 runs)" in top
    assert "| generator coverage: cells with ratio >= 0.5 | - | `default`: 1/2 cells (none in 1; median ratio 2.00)" in top


def test_report_without_coverage_says_not_run(tmp_path):
    inputs = _inputs(tmp_path)
    (inputs / "coverage" / "coverage.json").unlink()
    text = report.build(inputs, tmp_path / "REPORT.md", data=None).read_text()
    assert "*not run (`throwing coverage" in _section(text, "Generators: coverage battery")
    assert "| `l1@1.00` | 20/20, 0.5 s | 20/20, 0.012 s |" in _section(text, "Latent search on the battery")
    comp = _section(text, "Generator comparison")
    assert "| `run-x` | flow | flowy | 2.50 % (2.75 cm) | 90.0 % | 12.6 min | - | - | - | 1 / 2 | 1.5 s |" in comp
    assert "generator coverage" not in _section(text, "Paper vs this project")

    (inputs / "coverage" / "coverage.json").write_text(json.dumps({"cells": [{"cell": "x"}], "generators": {}}))
    for f in (inputs / "search_battery").iterdir():
        f.unlink()
    text = report.build(inputs, tmp_path / "REPORT.md", data=None).read_text()
    assert "*not run (`throwing search-battery" in _section(text, "Latent search on the battery")
    assert "*not run (" in _section(text, "Generator comparison")


def test_a_figure_that_cannot_be_written_ends_the_report(tmp_path, monkeypatch):
    """A full disk while copying a figure was swallowed as "could not read the inputs" and the report
    exited 0; a figure linked to a file elsewhere was written through."""
    import pytest

    from throwing.errors import UserError

    inputs = _inputs(tmp_path)
    (inputs / "coverage" / "coverage.png").write_bytes(b"\x89PNG fake")
    out = tmp_path / "rep" / "REPORT.md"

    def full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report.shutil, "copyfile", full)
    with pytest.raises(UserError, match="No space left"):
        report.build(inputs, out, data=None)
    assert not (tmp_path / "rep").exists()  # nothing half-made
    monkeypatch.undo()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (tmp_path / "rep2" / "figures").mkdir(parents=True)
    (tmp_path / "rep2" / "figures" / "coverage.png").symlink_to(victim)
    with pytest.raises(UserError, match="is a symbolic link"):
        report.build(inputs, tmp_path / "rep2" / "REPORT.md", data=None)
    assert victim.read_text() == "keep" and not (tmp_path / "rep2" / "REPORT.md").exists()
