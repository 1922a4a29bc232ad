"""Launch segmentation, z_F and labels on synthetic tracks and simulated shots."""

import math

import numpy as np
import pandas as pd
import pytest
from shotdata import shot_tables, simulate_shot

from pipeline.playfield import load_playfield
from pipeline.shots.labels import label_shot, label_shots, z_at_flip
from pipeline.shots.launch import LaunchParams, bat_clearance, launch_segment

PF = load_playfield("default")
BAT = PF.flippers["left"]
R = PF.ball.radius


def _line_track(n_launch=6, bounce=True, speed=2.5, hz=50.0):
    """Ball on the bat until the flip at t=0.1, then a straight launch, then a bounce."""
    t = np.arange(0.0, 0.1 + (n_launch + 4) / hz, 1 / hz)
    d = np.array([math.cos(1.2), math.sin(1.2)])
    p0 = np.array([0.03, 0.045])
    pos = np.tile(np.array([0.02, 0.02]), (t.size, 1))
    launched = t >= 0.1 + 0.03
    k = np.flatnonzero(launched)
    steps = np.arange(k.size) * speed / hz
    pos[k] = p0 + steps[:, None] * d
    if bounce:  # after n_launch frames the ball comes back down
        kb = k[n_launch:]
        turn = pos[k[n_launch - 1]] + (np.arange(1, kb.size + 1) * speed / hz)[:, None] * (
            np.array([0.9, -0.3]) / np.hypot(0.9, 0.3)
        )
        pos[kb] = turn
    return t, pos[:, 0], pos[:, 1], int(k[0])


def test_clearance_is_zero_on_the_raised_bat_surface():
    a = math.radians(BAT.up_deg)
    n = a + math.pi / 2
    s = 0.5  # halfway along: radius halfway between base and tip
    rad = BAT.base_radius + s * (BAT.tip_radius - BAT.base_radius)
    x = s * BAT.length * math.cos(a) + (rad + R) * math.cos(n)
    y = s * BAT.length * math.sin(a) + (rad + R) * math.sin(n)
    assert bat_clearance(BAT, [x], [y], R)[0] == pytest.approx(0.0, abs=1e-12)
    assert bat_clearance(BAT, [0.0], [0.0], R)[0] < 0


def test_segment_from_leaving_the_bat_to_the_bounce():
    t, x, y, first = _line_track(n_launch=6)
    seg = launch_segment(t, x, y, 0.1, BAT, R, LaunchParams())
    assert seg is not None
    start, stop = seg
    assert start >= first and stop - start == 6 - (start - first)
    # the bounce frame itself is not part of the launch
    assert bat_clearance(BAT, x[start : start + 1], y[start : start + 1], R)[0] >= 0.004


def test_no_launch_when_the_ball_leaves_slowly_or_downwards():
    t, x, y, _ = _line_track(speed=0.2, bounce=False)
    assert launch_segment(t, x, y, 0.1, BAT, R, LaunchParams()) is None
    t, x, y, _ = _line_track(bounce=False)
    assert launch_segment(t, x[::-1].copy(), y[::-1].copy(), 0.1, BAT, R, LaunchParams()) in (None,)


def test_unsorted_track_is_refused():
    with pytest.raises(ValueError, match="increase"):
        launch_segment([0.0, 0.02, 0.01], [0.0] * 3, [0.0] * 3, 0.0, BAT, R, LaunchParams())


def test_too_few_points_is_flagged_not_dropped(profile):
    t, x, y, _ = _line_track(n_launch=2)
    track = pd.DataFrame({"t": t, "x": x, "y": y, "phase": np.where(t < 0.1, "approach", "after")})
    row, phase = label_shot({"flip_time": 0.1, "flags": "unlabelled"}, track, PF, profile)
    assert row["flags"] == "too_few_launch_points"
    assert row["launch_points"] == 2 and math.isnan(row["beta1"])
    assert (phase == "launch").sum() == 2


def test_kalman_z_at_flip_of_a_constant_velocity_track(profile):
    rng = np.random.default_rng(0)
    t = np.arange(0, 0.4, 0.02)
    x = -0.05 + 0.4 * t + rng.normal(0, 0.0015, t.size)
    y = 0.08 - 0.3 * t + rng.normal(0, 0.0015, t.size)
    z = z_at_flip(t, x, y, 0.41, profile.kalman_params())
    assert z[:2] == pytest.approx((-0.05 + 0.4 * 0.41, 0.08 - 0.3 * 0.41), abs=0.005)
    assert z[2:] == pytest.approx((0.4, -0.3), abs=0.1)  # a constant-acceleration model
    assert z_at_flip([], [], [], 0.4, profile.kalman_params()) is None


def test_simulated_shot_labels_match_the_noise_free_truth(profile):
    for trigger in (0.0, 0.03, 0.05):
        got = []
        for noise in (0.0, 0.0015):
            ft, frames = simulate_shot("ramp_middle", trigger, 0.007, 11, noise=noise)
            track = pd.DataFrame(frames, columns=["t", "x", "y", "phase"])
            row, _ = label_shot({"flip_time": ft, "flags": "unlabelled"}, track, PF, profile)
            assert row["flags"] == ""
            got.append(row)
        # direction within ~2 degrees, the line at target A's height (y = 0.42 m) within
        # 1 cm, z_F position within 3 mm
        assert math.atan(got[1]["beta1"]) == pytest.approx(math.atan(got[0]["beta1"]), abs=0.035)
        at_a = [r["beta1"] * 0.42 + r["beta0"] for r in got]
        assert at_a[1] == pytest.approx(at_a[0], abs=0.01)
        assert got[1]["x_F"] == pytest.approx(got[0]["x_F"], abs=0.003)


def test_label_shots_counts_every_reason(profile):
    shots, tracks = shot_tables(4, 0, ("ramp_middle",))
    shots = shots.copy()
    shots.loc[1, "flags"] = "ball_lost"  # a collector's own flag is kept
    extra = shots.iloc[[0]].assign(shot_id=99)  # a shot with no track frames
    shots = pd.concat([shots, extra], ignore_index=True)
    out, tr, summary = label_shots(shots, tracks, PF, profile)
    assert len(out) == len(shots)
    reasons = summary["flag_reasons"]
    assert reasons["ball_lost"] == 1 and reasons["no_track"] == 1
    flagged = out["flags"] != ""
    assert summary["flagged"] == flagged.sum() >= 2
    assert summary["labelled"] + summary["flagged"] == len(out)
    assert sum(reasons.values()) == sum(len(f.split(",")) for f in out.loc[flagged, "flags"])
    assert set(tr["phase"]) == {"approach", "launch", "after"}
    good = out[out["flags"] == ""]
    assert good[["x_F", "beta1", "beta0"]].notna().all().all()
    assert (good["launch_points"] >= 3).all()


def test_missing_columns_are_named(profile):
    shots, tracks = shot_tables(4, 0, ("ramp_middle",))
    with pytest.raises(ValueError, match="flip_time"):
        label_shots(shots.drop(columns="flip_time"), tracks, PF, profile)


def test_decision_frames_are_those_the_controller_had():
    from pipeline.shots.labels import decision_frames

    t = np.arange(0.0, 0.2, 0.02)  # 50 Hz frames
    flip = 0.1 + 0.013  # fired 13 ms after the edge of the frame at 0.1
    # The decision was taken on the frame at 0.08 (lead 1); the frame at 0.10 came later.
    np.testing.assert_array_equal(np.flatnonzero(decision_frames(t, flip, 1)), range(5))
    np.testing.assert_array_equal(np.flatnonzero(decision_frames(t, flip, 0)), range(6))
    # Fired right at the edge of 0.10 (decided on 0.08), the actuator's 0.5 us jitter early
    # or late: the frames up to 0.08 either way.
    np.testing.assert_array_equal(np.flatnonzero(decision_frames(t, 0.1 - 5e-7, 1)), range(5))
    np.testing.assert_array_equal(np.flatnonzero(decision_frames(t, 0.1 + 5e-7, 1)), range(5))
    # One frame gives no period: it is kept, as with lead 0.
    np.testing.assert_array_equal(decision_frames(t[:1], 0.01, 1), [True])


def test_z_at_flip_from_the_decision_frame_predicts_over_the_lead(profile):
    # Constant acceleration: the filter's prediction over the extra period is exact, so the
    # decision-frame z_F matches the one from every frame before the flip.
    t = np.arange(0.0, 0.3, 0.02)
    x = 0.01 + 0.4 * t + 0.5 * 1.0 * t**2
    y = 0.03 - 0.3 * t
    flip = 0.2 + 0.007
    kalman = profile.kalman.model_copy(update={"sigma_b": 1e-4})
    late = profile.model_copy(update={"kalman": kalman, "lead_frames": 1})
    from pipeline.shots.labels import decision_frames

    z0 = z_at_flip(*(a[t < flip] for a in (t, x, y)), flip, late.kalman_params())
    keep = decision_frames(t, flip, late.lead_frames)
    assert keep.sum() == (t < flip).sum() - 1
    z1 = z_at_flip(t[keep], x[keep], y[keep], flip, late.kalman_params())
    assert z1 == pytest.approx(z0, abs=2e-3)
    assert z1[0] == pytest.approx(0.01 + 0.4 * flip + 0.5 * flip**2, abs=1e-3)


def test_label_shot_follows_the_profile(profile):
    # The launch judging: a two-frame launch is too few under the project's min_points (3),
    # and labelled when the profile's judging allows two.
    t, x, y, _ = _line_track(n_launch=2)
    track = pd.DataFrame({"t": t, "x": x, "y": y, "phase": np.where(t < 0.1, "approach", "after")})
    shot = {"flip_time": 0.1, "flags": "unlabelled"}
    assert profile.judging.min_points == 3
    two = profile.model_copy(
        update={"judging": profile.judging.model_copy(update={"min_points": 2})}
    )
    row, phase = label_shot(shot, track, PF, two)
    assert row["flags"] == "" and row["launch_points"] == 2 == (phase == "launch").sum()
    assert math.isfinite(row["beta1"]) and math.isfinite(row["beta0"])
    # The decision lead: z_F comes from the frames the controller had lead_frames before the
    # flip's frame edge, with the profile's Kalman filter.
    from pipeline.shots.labels import decision_frames

    tt = np.arange(0.0, 0.3, 0.02)
    acc = pd.DataFrame(
        {"t": tt, "x": 0.01 + 0.4 * tt + 0.5 * tt**2, "y": 0.03 - 0.3 * tt, "phase": "approach"}
    )
    flip = 0.2 + 0.007
    got = {}
    for lead in (1, 2):
        prof = profile.model_copy(update={"lead_frames": lead})
        row, _ = label_shot({"flip_time": flip, "flags": "unlabelled"}, acc, PF, prof)
        keep = decision_frames(tt, flip, lead)
        want = z_at_flip(tt[keep], acc.x[keep], acc.y[keep], flip, profile.kalman_params())
        got[lead] = [row[c] for c in ("x_F", "y_F", "xdot_F", "ydot_F")]
        assert got[lead] == pytest.approx(want, abs=1e-12)
    assert got[1] != pytest.approx(got[2], abs=1e-9)
