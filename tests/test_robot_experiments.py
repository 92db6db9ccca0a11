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
