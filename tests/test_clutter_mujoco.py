"""MuJoCo as the physical judge of a situation's solids (issue 19): the scene's geoms, the backend's
contacts, the analytic terms' agreement with it, verification and drawing (fast: ~30 s)."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before mujoco is imported

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest

from throwing import analytic, fileio, geometry, kinematics, model, mujoco_backend as mb, objective, samplers
from throwing.situation import Basket, Box, Situation
from throwing.spec import DEFAULT_SPEC as S

#: The issue's fence: low enough that many throws pass over it, in the way of the short ones.
FENCE = Situation(name="fence", box=(Box(0.85, 0.90, 0.0, 0.75),), target_role="condition")
#: A fence no throw clears (beyond the arm's reach, above every apex).
TALL = Situation(name="tall", box=(Box(0.95, 1.0, 0.0, 2.0),))
MIX = Situation(name="mix", box=(Box(0.95, 1.0, 0.0, 0.5), Box(-0.45, -0.3, 1.2, 1.35)),
                basket=Basket(1.1, 1.3, 0.15), ceiling_z=1.95)


@pytest.fixture(scope="module")
def throws():
    th, w = samplers.sample_valid(200, seed=0)
    return th, w, mb.simulate(th, w), analytic.simulate(th, w)


def far_throws(throws, n=12):
    th, w, plain, a = throws
    i = np.where(plain["released"] & (plain["landing_x"] > 1.05) & (a["landing_x"] > 1.05))[0][:n]
    assert len(i) == n
    return i


# ------------------------------------------------------------------ the scene
def test_solids_are_collision_geoms_with_pairs_and_sensors():
    import mujoco

    d = model.model_dir_for(S)
    plain = model.build(S, model_dir=d)
    M = model.build(S, situation=MIX, model_dir=d)
    m = M.model
    names = [name for name, _ in M.solids]
    assert names == ["obstacle0", "obstacle1", "basket_near", "basket_far", "ceiling"]
    assert M.solids[-1][1] == geometry.ceiling_box(1.95)
    for name, (x0, x1, z0, z1) in M.solids:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        pos, size = m.geom_pos[g], m.geom_size[g]
        np.testing.assert_allclose([pos[0] - size[0], pos[0] + size[0], pos[2] - size[2], pos[2] + size[2]],
                                   [x0, x1, z0, z1], atol=1e-12)
        assert size[1] == model.SOLID_HALF_DEPTH and m.geom_matid[g] >= 0  # drawn with its material
    solid = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names}
    ball = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ball")
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    pairs = [{int(m.pair_geom1[p]), int(m.pair_geom2[p])} for p in range(m.npair)]
    floor_pair = pairs.index({ball, floor})
    ball_pairs = [p for p, g in enumerate(pairs) if ball in g and g & solid]
    arm_pairs = [p for p, g in enumerate(pairs) if ball not in g and g & solid]
    n_arm = 3 + S.bowl_segments
    reach = [model.arm_can_reach(box) for _, box in M.solids]
    assert reach == [False, True, False, False, False]  # only the box above the shoulder is within reach
    assert len(ball_pairs) == 5 and len(arm_pairs) == n_arm
    assert m.npair == plain.model.npair + 5 + n_arm
    for p in ball_pairs:  # the ball's contact parameters, as with the floor
        for f in ("pair_solref", "pair_solimp", "pair_friction", "pair_dim", "pair_margin", "pair_gap"):
            np.testing.assert_array_equal(getattr(m, f)[p], getattr(m, f)[floor_pair])
    for p in arm_pairs:  # detection only
        assert m.pair_margin[p] == -model.ARM_SOLID_GAP and m.pair_gap[p] == model.ARM_SOLID_GAP
    assert M.sensor_ball_solid >= 0 and M.sensor_arm_solid >= 0
    # Flat limits only: visual slabs, no solid, no pair more; the model without a situation has none.
    flat = model.build(S, situation={"front_x_max": 0.5}, model_dir=d)
    assert flat.solids == () and flat.model.npair == plain.model.npair and flat.sensor_ball_solid == -1
    assert plain.solids == () and plain.sensor_arm_solid == -1
    assert model.check_model_files(S) == []
    # One compiled model per set of solids (a search does not rebuild it per population).
    other = dataclasses.replace(MIX, name="other", front_x_max=0.9, joint_angle_weight=3.0)
    assert mb.get_model(S, situation=MIX) is mb.get_model(S, situation=other)
    assert mb.get_model(S, situation=FENCE) is not mb.get_model(S)


# ------------------------------------------------------------------ the backend
def test_ball_bounces_off_a_tall_fence_and_lands_short(throws):
    th, w, plain, a = throws
    i = far_throws(throws)
    r = mb.simulate(th[i], w[i], situation=TALL)
    assert r["ball_obstacle_contact"].all() and (r["arm_obstacle_contacts"] == 0).all()
    landed = np.isfinite(r["landing_x"])
    assert landed.mean() >= 0.75
    assert (r["landing_x"][landed] <= 0.95 - S.ball_radius + 1e-3).all()  # physically, short of the fence
    assert (a["landing_x"][i] > 1.05).all()  # the analytic parabola flies through it
    # Without the situation (or with flat limits only) nothing changes.
    for sit in (None, Situation(front_x_max=0.6)):
        again = mb.simulate(th[i], w[i], situation=sit)
        for k in analytic.RESULT_FIELDS + mb.EXTRA_FIELDS:
            assert np.array_equal(again[k], plain[k][i], equal_nan=True), k
    assert not plain["ball_obstacle_contact"].any() and (plain["arm_obstacle_contacts"] == 0).all()


def test_clear_throws_land_where_they_do_without_the_fence(throws):
    th, w, plain, _ = throws
    r = mb.simulate(th, w, situation=FENCE)
    clear = ~r["ball_obstacle_contact"] & plain["released"]
    assert 10 < clear.sum() < len(th)
    np.testing.assert_allclose(r["landing_x"][clear], plain["landing_x"][clear], atol=1e-9)
    assert np.array_equal(r["release_time"][clear], plain["release_time"][clear])
    # Balls the ball's rolling friction holds on the fence's top never land: no throw.
    stuck = r["ball_obstacle_contact"] & np.isnan(r["landing_x"]) & plain["released"]
    assert not r["released"][stuck].any()


def test_ball_landing_inside_a_basket_touches_nothing(throws):
    th, w, plain, _ = throws
    done = 0
    for i in np.where(plain["released"])[0]:
        L = plain["landing_x"][i]
        b = Basket(L - 0.1, L + 0.1, 0.05)
        walls = geometry.basket_walls(b)
        if mb.flight_may_hit(plain["clear_state"][i:i + 1], walls, S)[0]:
            continue  # its parabola grazes a wall
        r = mb.simulate(th[i:i + 1], w[i:i + 1], situation=Situation(basket=b))
        assert not r["ball_obstacle_contact"][0]
        assert r["landing_x"][0] == pytest.approx(L, abs=1e-9)
        done += 1
        if done == 2:
            break
    assert done == 2


def _box_on_link2(th, w, t):
    q, _, _ = kinematics.joint_trajectory(th[None], w[None], S, t=np.array([t]))
    pts = kinematics.points(q, S)[0, :, :, 0]
    mid = (pts[0] + pts[1]) / 2
    return Box(mid[0] - 0.02, mid[0] + 0.02, mid[1] - 0.02, mid[1] + 0.02)


def test_arm_sweeping_through_a_box_is_counted_not_pushed(throws, monkeypatch):
    th, w, plain, _ = throws
    rows = np.where(plain["released"] & (plain["clear_time"] < 0.8))[0][:3]
    h = S.mj_timestep
    for t_box in (0.1, 0.95):  # before the release, and after the ball has left the batch
        for i in rows:
            sit = Situation(box=(_box_on_link2(th[i], w[i], t_box),), target_role="condition")
            r = mb.simulate(th[i:i + 1], w[i:i + 1], situation=sit)
            assert r["arm_obstacle_contacts"][0] > 0
            # Inactive contacts: the arm follows its reference as without the box.
            if not r["ball_obstacle_contact"][0]:
                np.testing.assert_array_equal(r["track_max"][0], plain["track_max"][i])
                assert r["landing_x"][0] == pytest.approx(plain["landing_x"][i], abs=1e-9)
            # As many steps as the reference's capsules overlap the box (+- the sensor's step).
            ts = np.arange(int(round(S.duration / h)) + 1) * h
            q, _, _ = kinematics.joint_trajectory(th[i:i + 1], w[i:i + 1], S, t=ts)
            a, b, rad, _ = geometry.arm_capsules(q, None, S)
            d = geometry.segment_box_distance(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1], sit.box[0].as_tuple())
            expected = int((d < rad[None, :, None]).any(axis=1).sum())
            assert abs(r["arm_obstacle_contacts"][0] - expected) <= 2, (r["arm_obstacle_contacts"][0], expected)
            # The analytic term sees it too.
            _, terms = objective.evaluate(th[i:i + 1], w[i:i + 1], sit)
            assert terms["box"][0] > 0
    # The screen that lets throws leave the batch early loses no contact: watching every arm to T
    # gives the same counts.
    sits = Situation(box=(_box_on_link2(th[rows[0]], w[rows[0]], 0.95), Box(0.95, 1.0, 0.0, 0.3)))
    some = np.r_[rows, np.arange(20)]
    r = mb.simulate(th[some], w[some], situation=sits)
    monkeypatch.setattr(mb, "ARM_SOLID_MARGIN", 10.0)
    full = mb.simulate(th[some], w[some], situation=sits)
    assert r["arm_obstacle_contacts"][0] > 0
    for k in ("arm_obstacle_contacts", "ball_obstacle_contact", "landing_x", "release_time", "valid"):
        assert np.array_equal(r[k], full[k], equal_nan=True), k


def test_analytic_clutter_terms_agree_with_mujoco_contacts(throws):
    """The analytic verdict (the ball's and the arm's clutter terms are 0) and MuJoCo's (no contact)
    on 200 random valid throws against the issue's fence."""
    th, w, plain, a = throws
    r = mb.simulate(th, w, situation=FENCE)
    _, terms = objective.evaluate(th, w, FENCE, landing_x=a["landing_x"], sim=a)
    clear_analytic = (terms["ball_box"] == 0) & (terms["box"] == 0)
    clear_mujoco = ~r["ball_obstacle_contact"] & (r["arm_obstacle_contacts"] == 0)
    agree = clear_analytic == clear_mujoco
    # Throws both backends land alike without the fence (released, within 2 cm): there the verdicts
    # differ only at grazes, where mm of the backends' release states decide.
    alike = plain["released"] & (np.abs(plain["landing_x"] - a["landing_x"]) <= 0.02)
    print(f"\nfence verdicts agree on {agree.mean():.1%} of {len(th)} throws ({(~clear_mujoco).sum()} touch "
          f"on mujoco, {(~clear_analytic).sum()} by the terms); {agree[alike].mean():.1%} of the "
          f"{alike.sum()} throws whose landings agree within 2 cm without the fence")
    assert 0.3 < (~clear_mujoco).mean() < 0.95  # the fence is in the way of some throws, not all
    assert agree[alike].mean() >= 0.95
    assert agree.mean() >= 0.95  # the bar; measured 96.5 % (the flight ends where the ball touches the floor)


# ------------------------------------------------------------------ verification
def test_verdict_and_other_backend_landing(throws):
    from search import engine
    from search.suite_report import _verify

    th, w, plain, _ = throws
    i = far_throws(throws, 1)
    v = engine.mujoco_verdict(th[i], w[i], TALL, 1.2)
    assert v["ball_obstacle_contact"] and not v["solved"] and v["objective"] >= 1
    assert set(v) == {"landing_x", "valid", "arm_obstacle_contacts", "ball_obstacle_contact", "objective", "solved"}
    free = engine.mujoco_verdict(th[i], w[i], Situation(target_role="condition"), 1.2)
    assert free["solved"] == bool(plain["valid"][i[0]]) and not free["ball_obstacle_contact"]
    four = engine.other_backend_landing(th[i], w[i], "analytic")
    assert len(four) == 4 and four[1] == pytest.approx(plain["landing_x"][i[0]])
    five = engine.other_backend_landing(th[i], w[i], "analytic", situation=TALL, with_contacts=True)
    assert five[0] == "mujoco" and five[4] == {"arm_obstacle_contacts": 0, "ball_obstacle_contact": True}
    assert five[1] < 0.95
    assert engine.other_backend_landing(th[i], w[i], "mujoco", situation=TALL, with_contacts=True)[4] is None
    # The suite's re-check: the cell's solids are in MuJoCo's scene, a contact is counted.
    runs = [{"motion": fileio.flatten(th[k:k + 1], w[k:k + 1])[0], "cell": c}
            for k, c in ((i[0], "tall@1.20"), (i[0], "free@1.20"))]
    other, x, ok, err, contacts = _verify(runs, "analytic", {"tall@1.20": TALL, "free@1.20": Situation()})
    assert err is None and other == "mujoco" and list(contacts) == [1, 0]
    assert x[0] < 0.95 and x[1] == pytest.approx(plain["landing_x"][i[0]])


def test_search_cli_reports_mujoco_contacts(tmp_path, capsys):
    from app.cli import main

    toml = tmp_path / "tall.toml"
    toml.write_text(TALL.to_toml())
    args = ["search", "--situation", str(toml), "--target", "1.2", "--space", "action", "--max-updates", "2",
            "--popsize", "6", "--quiet"]
    main(args + ["--json"])
    s = json.loads(capsys.readouterr().out)
    assert set(s["contacts_mujoco"]) == {"arm_obstacle_contacts", "ball_obstacle_contact"}
    main(args)
    assert "contacts on mujoco" in capsys.readouterr().out


# ------------------------------------------------------------------ drawing
def test_render_throw_bounces_off_the_fence_and_situation_reaches_the_scene(throws, tmp_path):
    from throwing import render

    th, w, _, _ = throws
    i = far_throws(throws, 1)[0]
    tr = render.throw_of(th[i], w[i], "mujoco", situation=TALL)
    assert tr["landing_x"] < 0.95
    states = render.replay(tr)
    assert (states["ball"][:, 0] <= 0.95 - S.ball_radius + 2e-3).all()  # never drawn inside the fence
    assert render.throw_of(th[i], w[i], "analytic", situation=TALL)["landing_x"] > 1.05
    # A search's stored situation keeps its solids for the drawing.
    p = tmp_path / "m.npz"
    fileio.save_npz(p, meta={"situation": MIX.to_dict()}, theta_init=th[i:i + 1], weights=w[i:i + 1])
    sit = render.situation_of_args(SimpleNamespace(situation=None, motions=p, behind_x_min=None, front_x_max=None,
                                               floor_min_height=None))
    assert sit.box == MIX.box and sit.basket == MIX.basket and sit.ceiling_z == MIX.ceiling_z


def test_plots_draw_the_solids(tmp_path):
    from search import plots

    plt = plots.pyplot()
    fig, ax = plt.subplots()
    plots.draw_limits(ax, MIX, 1.2, True)
    assert len(ax.patches) == 2 + 2 + 1  # boxes, basket walls, ceiling
    plt.close(fig)


@pytest.mark.parametrize("h", [-10.0, -0.1, -1e-4, 0.0, 0.2])
def test_every_accepted_floor_limit_compiles_for_the_renderer(h):
    """A floor limit below the ground (the schema takes -10 to 1.2 m) is drawn as a slab down to it:
    the scene compiles (it used to say "size 2 must be positive in geom" for any h < 0)."""
    m = model.build(situation=Situation(floor_min_height=h))
    import mujoco

    gid = mujoco.mj_name2id(m.model, mujoco.mjtObj.mjOBJ_GEOM, "floor_limit")
    assert gid >= 0 and m.model.geom_size[gid][2] > 0
