"""Ball and flipper tracker (thesis Figure 4.9): each step alone, rules 4(a)/4(b), bad
frames, flipper-up detection, and the whole tracker on drawn and on synthetic-camera frames."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipeline.camera.frame import Frame
from pipeline.sim.game import PinballGame
from pipeline.vision import steps
from pipeline.vision.background import AveragingBackground, GMMBackground
from pipeline.vision.tracker import BallTracker, DynamicMask, TrackerGeometry, TrackerParams

H, W = 240, 400
RADIUS = 9.0
BAT_COLOUR = (225, 225, 225)
LAMP = (slice(20, 40), slice(300, 330))


def _bat(pivot, angle_deg, length=70.0, base=11.0, tip=5.0) -> np.ndarray:
    """A bat polygon in pixels: the hull of a base and a tip circle."""
    a = math.radians(angle_deg)
    tipc = (pivot[0] + length * math.cos(a), pivot[1] + length * math.sin(a))
    pts = [
        (c[0] + r * math.cos(t), c[1] + r * math.sin(t))
        for c, r in ((pivot, base), (tipc, tip))
        for t in np.linspace(0, 2 * math.pi, 24, endpoint=False)
    ]
    return cv2.convexHull(np.array(pts, np.float32)).reshape(-1, 2).astype(np.float64)


# Left bat: pivot at the bottom-left, rests pointing down-right, raised pointing up-right.
LEFT_PIVOT, RIGHT_PIVOT = (60.0, 150.0), (60.0, 60.0)
# Image rows grow downwards: the left bat rests pointing down-right (+25 deg) and rises to
# point up-right; the right bat mirrors it. (pivot, rest, raised angle) per side.
SWINGS = {"left": (LEFT_PIVOT, 25.0, -20.0), "right": (RIGHT_PIVOT, -25.0, 20.0)}
BATS = {s: (_bat(p, rest), _bat(p, up)) for s, (p, rest, up) in SWINGS.items()}
# The angles past which each bat counts as up: 10% of the swing, the simulator's rule.
TRIGGER = {"left": _bat(LEFT_PIVOT, 25.0 - 4.5), "right": _bat(RIGHT_PIVOT, -25.0 + 4.5)}


def _playfield(rng: np.random.Generator) -> np.ndarray:
    """A fixed 'art' texture: a gradient with coloured shapes (the same for every frame)."""
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([50 + 0.2 * xx, 70 + 0.3 * yy, 100 + 0.1 * (xx + yy)], axis=-1)
    art = np.random.default_rng(3)
    for _ in range(25):
        c = (int(art.integers(0, W)), int(art.integers(0, H)))
        colour = art.integers(30, 200, 3).astype(float)
        cv2.circle(img, c, int(art.integers(5, 25)), colour.tolist(), -1)
    return img


BASE = _playfield(np.random.default_rng(0))


def scene(
    rng: np.random.Generator,
    ball=None,
    up=(),
    lamp_on=False,
    extra=None,
    noise=2.0,
    bats=None,
) -> np.ndarray:
    """A frame: the playfield, bats (raised for sides in ``up``), a blinking lamp, sensor
    noise, a chrome-like ball at ``ball`` = (u, v) and an ``extra`` blob (u, v, r)."""
    img = BASE.copy()
    if lamp_on:
        img[LAMP] = (60, 200, 240)
    for side, (rest, raised) in BATS.items():
        poly = raised if side in up else rest
        if bats and side in bats:
            poly = bats[side]
        cv2.fillPoly(img, [np.round(poly).astype(np.int32)], BAT_COLOUR, cv2.LINE_AA)
    if extra is not None:
        cv2.circle(img, (int(extra[0]), int(extra[1])), int(extra[2]), (250, 30, 250), -1)
    if ball is not None:
        # Sub-pixel disc with a bright highlight: a centroid exactly at ``ball`` by symmetry.
        yy, xx = np.mgrid[0:H, 0:W]
        d = np.hypot(xx - ball[0], yy - ball[1])
        cover = np.clip(RADIUS + 0.5 - d, 0.0, 1.0)[..., None]
        shade = 235 - 60 * np.clip(d / RADIUS, 0, 1)[..., None] ** 2
        img = img * (1 - cover) + shade * cover
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def empty_frames() -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.stack([scene(rng, lamp_on=rng.random() < 0.4) for _ in range(100)])


@pytest.fixture(scope="module")
def gmm(empty_frames) -> GMMBackground:
    return GMMBackground.fit(empty_frames)


def swinging(side: str) -> steps.FlipperShape:
    """The drawn bat of ``side`` as the tracker sees a swinging one (sweep and probe)."""
    pivot, rest, up = SWINGS[side]

    def centre_at(a, t):
        return np.asarray(pivot) + np.outer(70.0 * np.asarray(t), (math.cos(a), math.sin(a)))

    return steps.swinging_flipper(side, lambda a: _bat(pivot, math.degrees(a)), centre_at,
                                  math.radians(rest), math.radians(up), 0.1, (H, W))  # fmt: skip


def geometry() -> TrackerGeometry:
    outline = np.array([[5, 5], [W - 5, 5], [W - 5, H - 5], [5, H - 5]], float)
    exclude = [np.array([[W - 40, H - 40], [W - 5, H - 40], [W - 5, H - 5], [W - 40, H - 5]])]
    mask = steps.fixed_mask((H, W), outline, exclude)
    return TrackerGeometry((H, W), RADIUS, mask, [swinging(s) for s in BATS])


@pytest.fixture
def tracker(gmm) -> BallTracker:
    return BallTracker(gmm, geometry(), TrackerParams(kernel=3, acquire_stride=2))


# --- single steps --------------------------------------------------------------------------


def test_clip_region_and_crop():
    assert steps.clip_region(None, (10, 20)) == (0, 0, 20, 10)
    assert steps.clip_region((-5, 3, 10, 100), (10, 20)) == (0, 3, 5, 7)
    assert steps.clip_region((30, 3, 10, 10), (10, 20))[2] == 0
    img = np.arange(200).reshape(10, 20)
    assert steps.crop(img, (2, 3, 4, 5)).shape == (5, 4)
    assert steps.crop(img, (2, 3, 4, 5))[0, 0] == img[3, 2]


def test_background_subtraction_and_threshold(gmm):
    rng = np.random.default_rng(2)
    frame = scene(rng, ball=(200.0, 120.0))
    region = (150, 80, 100, 80)
    fg = steps.subtract_background(gmm, frame, region)
    assert fg.shape == (80, 100)
    binary = steps.threshold(fg, 200)
    assert set(np.unique(binary)) <= {0, 255}
    # The ball is foreground, the playfield around it is not.
    assert binary[40, 50] == 255
    assert binary[5, 5] == 0
    # A MOG2-style shadow label (127) is dropped, full foreground kept.
    labels = np.array([[0, 127, 255]], np.uint8)
    assert steps.threshold(labels, 200).tolist() == [[0, 0, 255]]


def test_fixed_mask_keeps_the_playfield_only():
    mask = geometry().fixed_mask
    assert mask[H // 2, W // 2] == 255
    assert mask[1, 1] == 0  # outside the outline
    assert mask[H - 10, W - 10] == 0  # an excluded glare spot
    binary = np.full((20, 20), 255, np.uint8)
    steps.apply_mask(binary, mask, (0, 0, 20, 20))
    assert binary[0, 0] == 0 and binary[10, 10] == 255


def test_dilation_then_erosion_joins_a_split_ball_without_growing_it():
    binary = np.zeros((40, 40), np.uint8)
    cv2.circle(binary, (20, 20), 8, 255, -1)
    binary[:, 19:21] = 0  # a reflection splits the ball in two halves
    assert len(steps.find_blobs(binary, (0, 0, 40, 40))) == 2
    closed = steps.close_gaps(binary, 5)
    blobs = steps.find_blobs(closed, (0, 0, 40, 40))
    assert len(blobs) == 1
    assert abs(blobs[0].area - math.pi * 64) < 0.15 * math.pi * 64
    assert steps.close_gaps(binary, 1) is binary


def test_blobs_are_in_full_frame_pixels():
    binary = np.zeros((30, 30), np.uint8)
    cv2.rectangle(binary, (10, 5), (19, 14), 255, -1)
    (blob,) = steps.find_blobs(binary, (100, 200, 30, 30))
    assert blob.box == (110, 205, 10, 10)
    # A 10 px square's contour runs through its edge pixels' centres: 9 px across.
    assert blob.size == pytest.approx((9 * 4 / math.sqrt(12), 9 * 4 / math.sqrt(12)), rel=0.01)
    assert blob.centroid == pytest.approx((114.5, 209.5), abs=0.6)
    assert steps.find_blobs(binary, (0, 0, 30, 30), min_area=200) == []


def test_ball_test_by_area_and_box():
    none = np.zeros((1, 1, 2), np.int32)
    ball = steps.Blob(math.pi * 81, (0, 0, 18, 18), (9, 9), none, (18.0, 18.0))
    bar = steps.Blob(math.pi * 81, (0, 0, 60, 5), (30, 2), none, (60.0, 5.0))
    speck = steps.Blob(10.0, (0, 0, 3, 3), (1, 1), none, (3.0, 3.0))
    assert steps.is_ball(ball, 9.0)
    assert not steps.is_ball(bar, 9.0)
    assert not steps.is_ball(speck, 9.0)
    far = steps.Blob(ball.area, (50, 50, 18, 18), (59, 59), none, ball.size)
    assert steps.pick_ball([ball, bar, far], 9.0, near=(60, 60)) is far
    assert steps.pick_ball([bar, speck], 9.0) is None


def test_search_region_follows_the_ball_and_clips():
    assert steps.search_region(None, 50, (H, W)) is None  # lost: the whole frame
    assert steps.search_region((100, 100), 50, (H, W)) == (75, 75, 50, 50)
    assert steps.search_region((100, 100), 50, (H, W), velocity_uv=(20, -10)) == (95, 65, 50, 50)
    assert steps.search_region((5, 5), 50, (H, W)) == (0, 0, 30, 30)


def test_the_flipper_mask_covers_a_bat_half_way_through_its_swing():
    """A flip starts and ends between two frames: a bat seen half-way up is masked as the
    raised one is (its tip, about a ball's size, passed for the ball 20-60 px off)."""
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.overhead import overhead_camera
    from pipeline.playfield import load_playfield
    from pipeline.vision.tracker import flipper_polygon, geometry_from_playfield

    pf = load_playfield("default")
    mapping = PlayfieldMapping.from_pose(overhead_camera(pf))
    geo = geometry_from_playfield(pf, mapping, (1140, 2048))
    spec = pf.flippers["left"]
    shape = next(f for f in geo.flippers if f.side == "left")
    rest, up = math.radians(spec.rest_deg), math.radians(spec.up_deg)
    for frac in (0.3, 0.5, 0.7):
        half = mapping.to_pixels(flipper_polygon(spec, rest + frac * (up - rest)))
        inside = np.zeros((1140, 2048), np.uint8)
        cv2.fillPoly(inside, [np.round(half).astype(np.int32)], 1)
        for sweep, covered in (((), False), (shape.sweep, True)):
            mask = steps.flipper_mask((1140, 2048), [replace(shape, sweep=sweep)], {"left": True})
            assert bool(np.mean(mask[inside > 0] == 0) > 0.99) is covered, (frac, len(sweep))


def test_flipper_shape_and_mask():
    rest, up = BATS["left"]
    shape = steps.flipper_shape("left", rest, up, TRIGGER["left"], (H, W))
    assert shape.zone.shape == (shape.region[3], shape.region[2])
    assert 0 < shape.area < 0.5 * cv2.contourArea(rest.astype(np.float32))
    mask = steps.flipper_mask((H, W), [shape], {"left": True})
    pivot_tip = np.round(up.mean(axis=0)).astype(int)
    assert mask[pivot_tip[1], pivot_tip[0]] == 0
    assert mask[H // 2, W - 50] == 255
    assert steps.flipper_mask((H, W), [shape], {"left": False}) is None
    with pytest.raises(ValueError, match="outside"):
        steps.flipper_shape("left", rest + 5000, up + 5000, TRIGGER["left"] + 5000, (H, W))
    with pytest.raises(ValueError, match="trigger"):
        steps.flipper_shape("left", rest, up, rest, (H, W))


def test_centroid_to_playfield_uses_the_mapping():
    class Scale:
        def to_playfield(self, uv):
            return np.asarray(uv) * 0.001

    assert steps.centroid_to_playfield((100.0, 50.0), Scale()) == pytest.approx((0.1, 0.05))
    assert steps.centroid_to_playfield((100.0, 50.0), None) is None


# --- flipper-up detection ------------------------------------------------------------------


@pytest.mark.parametrize("up", [(), ("left",), ("right",), ("left", "right")])
def test_flipper_up_detection(tracker, up):
    rng = np.random.default_rng(4)
    for _ in range(3):
        got = tracker.flippers(scene(rng, up=up, lamp_on=rng.random() < 0.5))
        assert got == {"left": "left" in up, "right": "right" in up}


@pytest.mark.parametrize("fraction, up", [(0.0, False), (0.03, False), (0.2, True), (0.6, True)])
def test_a_bat_counts_as_up_past_a_tenth_of_its_swing(tracker, fraction, up):
    rng = np.random.default_rng(15)
    bat = _bat(LEFT_PIVOT, 25.0 - fraction * 45.0)
    assert tracker.flippers(scene(rng, bats={"left": bat}))["left"] is up


def test_a_ball_in_a_flipper_zone_is_not_a_raised_bat(tracker):
    rng = np.random.default_rng(5)
    shape = tracker.geo.flippers[0]
    ys, xs = np.nonzero(shape.zone)
    u, v = xs.mean() + shape.region[0], ys.mean() + shape.region[1]
    assert tracker.flippers(scene(rng, ball=(u, v))) == {"left": False, "right": False}


# --- the dynamic mask ----------------------------------------------------------------------


def test_dynamic_mask_entries_expire_and_are_removed():
    dyn = DynamicMask((50, 80), ttl=3)
    dyn.add((10, 10, 10, 10), frame=0)
    dyn.add((-5, 40, 10, 30), frame=1)  # clipped to the image
    assert len(dyn) == 2 and dyn.allowed[15, 15] == 0 and dyn.allowed[45, 2] == 0
    assert dyn.covers((0, 0, 12, 12)) and not dyn.covers((40, 0, 5, 5))
    assert dyn.remove_at((15, 15)) == 1
    assert dyn.allowed[15, 15] == 255 and dyn.allowed[45, 2] == 0
    dyn.expire(frame=3)
    assert len(dyn) == 1
    dyn.expire(frame=4)
    assert len(dyn) == 0 and dyn.allowed.min() == 255


def test_rule_4a_masks_other_blobs_and_rule_4b_unmasks_the_ball(gmm):
    # A search square wide enough to hold the other object beside the ball.
    params = TrackerParams(kernel=3, acquire_stride=2, search_diameters=5.0)
    tracker = BallTracker(gmm, geometry(), params)
    rng = np.random.default_rng(6)
    extra = (240.0, 120.0, 8)
    det = tracker.track(scene(rng, ball=(200.0, 120.0), extra=extra))
    assert det.found and det.uv == pytest.approx((200.0, 120.0), abs=1.0)
    # Rule 4(a): the other object beside the ball is now masked.
    assert len(tracker.dynamic) == 1
    assert tracker.dynamic.allowed[120, 240] == 0
    det = tracker.track(scene(rng, ball=(202.0, 120.0), extra=extra))
    assert det.found and det.uv == pytest.approx((202.0, 120.0), abs=1.0)
    # Rule 4(b): the ball rolls into the masked box; it is found there and the box unmasked.
    det = tracker.track(scene(rng, ball=(241.0, 121.0)))
    assert det.found and det.uv == pytest.approx((241.0, 121.0), abs=1.0)
    assert len(tracker.dynamic) == 0


def test_a_ball_sized_object_beside_the_ball_stays_masked_while_the_ball_is_tracked(gmm):
    # The square searched each frame (no window first: it would not read the decoy).
    tracker = BallTracker(gmm, geometry(), TrackerParams(kernel=3, window_first=False))
    rng = np.random.default_rng(7)
    assert tracker.track(scene(rng, ball=(150.0, 100.0))).uv == pytest.approx((150, 100), abs=1)
    decoy = (190.0, 100.0, RADIUS)  # appears inside the search square, a ball's twin
    for k in range(1, 4):
        det = tracker.track(scene(rng, ball=(150.0 + 2 * k, 100.0), extra=decoy))
        assert det.found and det.uv == pytest.approx((150.0 + 2 * k, 100.0), abs=1.0)
    assert len(tracker.dynamic) == 1 and tracker.dynamic.allowed[100, 190] == 0


def _squares_searched(tracker, monkeypatch) -> list:
    """The regions the tracker's strided square pass reads from now on."""
    seen = []
    strided = tracker._search_strided

    def spy(image, region, *args):
        seen.append(region)
        return strided(image, region, *args)

    monkeypatch.setattr(tracker, "_search_strided", spy)
    return seen


def test_a_tracked_ball_is_found_in_a_window_around_its_prediction(gmm, monkeypatch):
    """Steady motion: the ball is where its last velocity puts it, so each frame reads a
    window about a ball's size there, not the square; the centres are those the square's
    search gives."""
    rng = np.random.default_rng(41)
    path = [(120.0 + 4.3 * i, 90.0 + 2.1 * i) for i in range(13)]
    frames = [scene(rng, ball=uv) for uv in path]
    square = BallTracker(gmm, geometry(), TrackerParams(kernel=3, window_first=False))
    windowed = BallTracker(gmm, geometry(), TrackerParams(kernel=3))
    squares = _squares_searched(windowed, monkeypatch)
    for frame, uv in zip(frames, path, strict=True):
        a, b = square.track(frame), windowed.track(frame)
        assert a.found and b.found
        assert b.uv == pytest.approx(a.uv, abs=0.05) and b.uv == pytest.approx(uv, abs=0.5)
    # Frame 0 is found in the whole frame; frame 1 has no velocity yet (the ball moved
    # half a radius from where the window looks) and is found in the square.
    assert len(squares) == 1


def test_a_ball_away_from_its_prediction_is_found_in_the_square(gmm, monkeypatch):
    """A bounce: the ball is two diameters off where its velocity put it, outside the
    window, and the square's search finds it."""
    rng = np.random.default_rng(42)
    tracker = BallTracker(gmm, geometry(), TrackerParams(kernel=3))
    for i in range(3):
        assert tracker.track(scene(rng, ball=(150.0 + 3 * i, 120.0))).found
    squares = _squares_searched(tracker, monkeypatch)
    det = tracker.track(scene(rng, ball=(159.0, 120.0 + 4 * RADIUS)))
    assert det.found and det.uv == pytest.approx((159.0, 120.0 + 4 * RADIUS), abs=1.0)
    assert len(squares) == 1


def test_no_window_over_a_masked_box(gmm, monkeypatch):
    """A box masked beside the ball (rule 4(a)) that the window would take in: the square's
    search, which measures the ball only around its own blob, is used instead."""
    rng = np.random.default_rng(43)
    tracker = BallTracker(gmm, geometry(), TrackerParams(kernel=3))
    for i in range(3):
        assert tracker.track(scene(rng, ball=(150.0 + 3 * i, 120.0))).found
    tracker.dynamic.add((170, 110, 4, 4), tracker.frame_index)  # inside the next window
    squares = _squares_searched(tracker, monkeypatch)
    det = tracker.track(scene(rng, ball=(159.0, 120.0)))
    assert det.found and det.uv == pytest.approx((159.0, 120.0), abs=1.0)
    assert len(squares) == 1


# --- bad frames ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, words",
    [
        (None, "missing"),
        (np.zeros((0, 0, 3), np.uint8), "empty"),
        (np.zeros((H, W + 1, 3), np.uint8), "shape"),
        (np.zeros((H, W), np.uint8), "shape"),
        (np.zeros((H, W, 3), np.float32), "dtype"),
        ("not an image", "str"),
    ],
)
def test_bad_frames_give_no_ball_and_a_reason(tracker, bad, words):
    det = tracker.track(bad)
    assert not det.found and "bad frame" in det.reason and words in det.reason
    # The tracker goes on working afterwards.
    det = tracker.track(scene(np.random.default_rng(8), ball=(200.0, 100.0)))
    assert det.found


def test_truncated_frame_buffer_gives_no_ball(tracker):
    frame = scene(np.random.default_rng(9), ball=(200.0, 100.0))
    torn = frame.reshape(-1)[: frame.size // 2].reshape(H // 2, W, 3)
    assert not tracker.track(torn).found


def test_geometry_and_model_sizes_must_agree(gmm):
    geo = geometry()
    small = TrackerGeometry((H // 2, W // 2), RADIUS, geo.fixed_mask[: H // 2, : W // 2], [])
    with pytest.raises(ValueError, match="build both for the same camera"):
        BallTracker(gmm, small)


# --- the whole tracker on drawn frames -----------------------------------------------------


def test_tracks_a_moving_ball_past_raised_flippers_and_blinking_lamps(tracker, tmp_path):
    rng = np.random.default_rng(10)
    errors, found = [], 0
    path = [(120 + 3.5 * i, 120 + 70 * math.sin(i / 9)) for i in range(60)]
    for i, (u, v) in enumerate(path):
        up = ("left",) if (i // 10) % 2 else ()
        det = tracker.track(scene(rng, ball=(u, v), up=up, lamp_on=i % 3 == 0))
        assert det.flippers_up == {"left": bool(up), "right": False}
        if det.found:
            found += 1
            errors.append(math.dist(det.uv, (u, v)))
    assert found == len(path)
    # Edge pixels of the shaded ball that match the art under it move the centroid a little.
    assert np.sqrt(np.mean(np.square(errors))) < 0.5 and max(errors) < 1.5
    # Tracked frames search a square, not the frame.
    assert det.region is not None and det.region[2] < W


def test_lost_ball_is_found_again_in_the_whole_frame(tracker):
    rng = np.random.default_rng(11)
    assert tracker.track(scene(rng, ball=(120.0, 100.0))).found
    for _ in range(tracker.p.max_coast_frames + 1):  # gone long enough to be lost
        det = tracker.track(scene(rng))
        assert not det.found and "no ball" in det.reason
    assert tracker.last_uv is None
    det = tracker.track(scene(rng, ball=(330.0, 180.0)))  # far outside the old square
    assert det.found and det.uv == pytest.approx((330.0, 180.0), abs=1.0)


def test_ball_beside_a_raised_flipper_is_found(tracker):
    rng = np.random.default_rng(12)
    rest, up = BATS["left"]
    tip = up[np.argmax(up[:, 0])]
    ball = (tip[0] - 25.0, tip[1] - RADIUS - 6.0)
    det = tracker.track(scene(rng, ball=ball, up=("left",)))
    assert det.flippers_up["left"]
    assert det.found and math.dist(det.uv, ball) < 1.5


def test_averaging_model_works_in_the_same_tracker(empty_frames):
    avg = AveragingBackground.fit(empty_frames, threshold=30.0)
    tr = BallTracker(avg, geometry(), TrackerParams(kernel=3, acquire_stride=2))
    det = tr.track(scene(np.random.default_rng(13), ball=(250.0, 90.0)))
    assert det.found and det.uv == pytest.approx((250.0, 90.0), abs=1.0)


def test_debug_mode_writes_annotated_frames(gmm, tmp_path):
    tr = BallTracker(gmm, geometry(), TrackerParams(kernel=3, acquire_stride=2), debug_dir=tmp_path)
    rng = np.random.default_rng(14)
    tr.track(scene(rng, ball=(200.0, 100.0)))
    tr.track(scene(rng, ball=(205.0, 100.0), up=("right",)))
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["000000_frame.png", "000001_frame.png", "000001_mask.png"] or set(names) >= {
        "000000_frame.png",
        "000001_frame.png",
        "000001_mask.png",
    }
    img = cv2.imread(str(tmp_path / "000001_frame.png"))
    assert img.shape == (H, W, 3)


# --- end to end on the synthetic camera ----------------------------------------------------


@pytest.fixture(scope="module")
def half_camera():
    """The synthetic camera at half the thesis' resolution and its GI-compensated GMM."""
    from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
    from pipeline.vision.illumination import GainCompensated, normalise_frames

    camera = SyntheticCamera("default", SyntheticCameraParams(width=1024, height=570), seed=3)
    # The thesis' N = 100 empty frames (the background stage's): with fewer, a rarely lit
    # lamp is missing from the model and passes for a ball while the ball is in a ramp.
    empty = np.stack([f.image for f in camera.empty_frames(100)])
    return camera, GainCompensated(GMMBackground.fit(normalise_frames(empty)))


@pytest.mark.slow
def test_end_to_end_on_the_synthetic_camera(half_camera):
    """Scripted play through the synthetic camera (lamps, GI, shake, blur, noise) at half the
    thesis' resolution: visible frames found within 3 px, no false ones, flippers right."""
    from pipeline.vision.evaluate import MethodRun, evaluate, play_frames, summarise, tracker_for

    camera, model = half_camera
    run = MethodRun.of("gmm", tracker_for(camera, model))
    n = 150
    frames = evaluate(play_frames(camera, "default", 5, n, 50.0), [run], n, progress=False)
    m = summarise(frames, run.tracker.radius)["gmm"]
    assert m["visible_frames"] > 0.9 * n
    assert m["detection_rate"] >= 0.97
    assert m["false_detection_pct"] <= 1.0
    assert m["flipper_accuracy"] >= 0.99
    assert m["centroid_rms_px"] <= 1.0


@pytest.mark.slow
def test_still_balls_are_measured_without_an_outward_bias(half_camera):
    """Balls at rest all over the table: the tracked centre is not pushed away from the
    image centre. The chrome's rim mirrors the table next to the ball; were the floor it
    mirrors looked up in the plane of the ball's centre instead of the playfield's (off by
    the parallax), the outer rim would read as foreground more than the inner one and the
    centre would land ~0.4 px out (0.6 px at full resolution); a sigma floor of 1 grey
    level did the same through the noise at the rim."""
    from pipeline.vision.evaluate import tracker_for

    camera, model = half_camera
    tracker = tracker_for(camera, model)
    game = PinballGame("default", seed=0)
    rest = {s: float(game.flipper_angle(s)) for s in ("left", "right")}
    t, rng = camera.pf.table, np.random.default_rng(4)
    centre = camera.model.camera_matrix[:2, 2]
    radial = []
    for k in range(60):
        x = rng.uniform(t.x_min + 0.03, t.x_max - 0.03)
        y = rng.uniform(t.y_min + 0.1, t.y_max - 0.03)
        image, uv = camera._compose(1000.0 + 0.37 * k, rest, (x, y, 0.0, 0.0), (0, 0), set())
        if uv is None:
            continue
        tracker.reset()
        det = tracker.track(Frame(image, k, k, None))
        if det.found and math.dist(det.uv, uv) < 3:
            out = np.subtract(uv, centre) / np.linalg.norm(np.subtract(uv, centre))
            radial.append(float(np.dot(np.subtract(det.uv, uv), out)))
    assert len(radial) >= 45
    assert abs(np.mean(radial)) < 0.28, np.mean(radial)


# --- illumination, shadows and shake; the MOG2 peer ----------------------------------------


def _gi(frame: np.ndarray, gain) -> np.ndarray:
    return np.clip(np.rint(frame * np.asarray(gain, float)), 0, 255).astype(np.uint8)


def test_gi_compensation_keeps_a_recoloured_table_background(gmm):
    from pipeline.vision.illumination import GainCompensated

    frame = _gi(scene(np.random.default_rng(20)), (0.85, 1.0, 1.1))
    raw = np.mean(gmm.foreground(frame) == 255)
    model = GainCompensated(gmm)
    model.begin_frame(frame)
    assert model.gain == pytest.approx((0.85, 1.0, 1.1), abs=0.02)
    assert model.shift == (0, 0)
    fixed = np.mean(model.foreground(frame) == 255)
    assert raw > 0.3 and fixed < 0.08


def test_a_clipped_value_stays_clipped_when_the_gain_is_undone():
    """A lit insert the sensor clips reads 255 at any GI: 255 / g is no value it ever had,
    so the gain correction leaves it at 255 (numpy and the C kernel's look-up table)."""
    from pipeline.vision import kernel
    from pipeline.vision.illumination import GainCompensated, undo_gain

    lut = kernel.gain_lut(np.array([1 / 1.2, 1.0, 1.3], np.float32))
    assert (lut[:, 255] == 255).all() and lut[0, 240] == 200 and lut[2, 100] == 130
    src = np.array([[[255, 240, 100]]], np.uint8)
    assert undo_gain(src, np.diag([1 / 1.2, 1 / 1.2, 1.3])).tolist() == [[[255, 200, 130]]]
    rng = np.random.default_rng(22)
    patch = (slice(100, 130), slice(200, 240))
    frames = []
    for _ in range(30):
        f = scene(rng)
        f[patch] = 255
        frames.append(f)
    model = GainCompensated(GMMBackground.fit(np.stack(frames)))
    frame = _gi(scene(rng), (1.2, 1.2, 1.2))  # a brighter GI; the insert stays clipped
    frame[patch] = 255
    model.begin_frame(frame)
    assert model.gain == pytest.approx((1.2, 1.2, 1.2), abs=0.03)
    fg = model.foreground(frame)
    assert np.mean(fg[patch] == 255) < 0.01
    assert np.mean(fg == 255) < 0.08


def test_normalise_frames_divides_out_each_frames_gain():
    from pipeline.vision.illumination import normalise_frames

    rng = np.random.default_rng(21)
    base = np.stack([scene(rng) for _ in range(6)])
    gains = [(1.0, 1.0, 1.0), (0.9, 1.05, 1.0), (1.1, 0.9, 0.95)] * 2
    lit = np.stack([_gi(f, g) for f, g in zip(base, gains, strict=True)])
    out = normalise_frames(lit).astype(float)
    spread_before = lit.astype(float).std(axis=0).mean()
    assert out.std(axis=0).mean() < 0.5 * spread_before


def test_a_shadow_is_labelled_not_foreground():
    from pipeline.vision.illumination import label_shadows

    mean = np.full((20, 20, 3), (80.0, 120.0, 160.0), np.float32)
    image = mean.astype(np.uint8).copy()
    image[2:8, 2:8] = (mean[0, 0] * 0.6).astype(np.uint8)  # darkened table: a shadow
    image[12:18, 12:18] = (230, 230, 240)  # the ball
    fg = np.zeros((20, 20), np.uint8)
    fg[2:8, 2:8] = fg[12:18, 12:18] = 255
    label_shadows(fg, image, mean)
    assert (fg[2:8, 2:8] == 127).all() and (fg[12:18, 12:18] == 255).all()


def test_a_shadow_over_a_lit_lamp_is_a_shadow_too():
    """Against a lamp's off colour alone, its lit state darkened is no uniform darkening."""
    from pipeline.vision.illumination import label_shadows

    off = np.full((10, 10, 3), (60.0, 40.0, 30.0), np.float32)
    lit = np.full((10, 10, 3), (230.0, 150.0, 60.0), np.float32)
    image = (lit * 0.55).astype(np.uint8)  # the lit lamp in the ball's shadow
    fg = np.full((10, 10), 255, np.uint8)
    assert (label_shadows(fg.copy(), image, off) == 255).all()
    assert (label_shadows(fg, image, [off, lit]) == 127).all()


def test_a_shadow_over_a_lit_lamp_under_a_coloured_gi_is_a_shadow():
    """A lamp is its own light: its part of the value stays when the GI gain changes, so
    with the gain divided out the shadow over it is the unlit colour plus the lamp's part
    times the inverse gain, darkened; against the lit colour as fitted it reads coloured."""
    from pipeline.vision.illumination import label_shadows

    off = np.full((10, 10, 3), (60.0, 40.0, 30.0), np.float32)
    lit = np.full((10, 10, 3), (230.0, 150.0, 60.0), np.float32)
    gain = np.array([1.22, 0.97, 0.83], np.float32)  # the GI's reach in the stages' play
    seen = (gain * off + (lit - off)) * 0.6  # what the camera sees in the ball's shadow
    image = np.rint(seen / gain).astype(np.uint8)  # the gain divided out
    fg = np.full((10, 10), 255, np.uint8)
    assert (label_shadows(fg.copy(), image, [off, lit]) == 255).all()
    inverse = (1.0 / gain).astype(np.float32)
    assert (label_shadows(fg, image, [off, lit], inverse_gain=inverse) == 127).all()


def test_a_shadow_over_black_print_is_a_shadow_a_brighter_pixel_is_not():
    """A fiducial's black has no channel bright enough for a ratio: darkened, it is the
    ball's shadow (which, left foreground, glued itself to the ball 9-11 px off)."""
    from pipeline.vision.illumination import label_shadows

    black = np.full((10, 10, 3), (18.0, 22.0, 15.0), np.float32)
    fg = np.full((10, 10), 255, np.uint8)
    shadow = np.rint(black * 0.55).astype(np.uint8)
    assert (label_shadows(fg.copy(), shadow, black) == 127).all()
    assert (label_shadows(fg.copy(), shadow, [black, black + 40.0]) == 127).all()
    brighter = (black + 12.0).astype(np.uint8)
    assert (label_shadows(fg, brighter, black) == 255).all()


def _disc(shape, centre, r, value=255):
    img = np.zeros(shape, np.uint8)
    cv2.circle(img, (round(centre[0] * 16), round(centre[1] * 16)), round(r * 16), value, -1,
               lineType=cv2.LINE_AA, shift=4)  # fmt: skip
    return np.where(img >= 128, np.uint8(255), np.uint8(0))


def test_circle_fit_ignores_a_bitten_rim_and_an_attached_crescent():
    r, c = 20.0, (60.3, 55.7)
    binary = _disc((120, 120), c, r)
    binary[:, :45] = 0  # a rim eaten away on the left (mirrored table taken for shadow)
    binary |= _disc((120, 120), (c[0] + 17, c[1] + 9), 0.5 * r)  # a shadow piece glued on
    (blob,) = steps.find_blobs(binary, (0, 0, 120, 120), 12)
    assert math.dist(blob.centroid, c) > 3  # the blob's centroid is pulled pixels off
    start = steps.refine_centroid(binary, (0, 0, 120, 120), blob.centroid, r)  # as step 10
    assert math.dist(start, c) > 2
    uv = steps.fit_circle(blob.contour, start, r, tol=2.0, min_arc=0.3)
    assert uv is not None and math.dist(uv, c) < 0.5
    # An outline that is no ball's circle gives no fit.
    square = np.zeros((120, 120), np.uint8)
    square[20:100, 20:100] = 255
    (sq,) = steps.find_blobs(square, (0, 0, 120, 120))
    assert steps.fit_circle(sq.contour, sq.centroid, r, tol=2.0, min_arc=0.3) is None


def test_ball_touching_a_bigger_blob_is_found_by_its_disc():
    r, c = 15.0, (50.0, 52.0)
    binary = _disc((110, 160), c, r)
    binary[20:90, 62:150] = 255  # a bumper's skirt the ball touches
    region = (0, 0, 160, 110)
    blobs = steps.find_blobs(binary, region, 12)
    assert steps.pick_ball(blobs, r) is None  # one blob, far too big for a ball
    ball = steps.ball_in_merged(binary, region, blobs, r, near=(48.0, 50.0), tol=1.5)
    assert ball is not None and math.dist(ball.centroid, c) < 0.7
    # Nothing ball-like where the ball should be: nothing.
    binary[:, :62] = 0
    blobs = steps.find_blobs(binary, region, 12)
    assert steps.ball_in_merged(binary, region, blobs, r, near=(48.0, 50.0), tol=1.5) is None


def test_a_ball_half_under_a_bats_mask_is_found_by_its_free_arc():
    r, c = 15.0, (50.4, 52.3)
    allowed = np.full((110, 160), 255, np.uint8)
    allowed[:, :54] = 0  # the raised bat's mask covers most of the ball
    binary = cv2.bitwise_and(_disc((110, 160), c, r), allowed)
    region = (0, 0, 160, 110)
    blobs = steps.find_blobs(binary, region, 12)
    assert steps.pick_ball(blobs, r) is None  # what is left is no ball's blob
    # A bounce: the ball is far from where it was predicted, and still found.
    ball = steps.ball_from_arc(blobs, r, (c[0] - 12, c[1] + 8), 1.5, allowed)
    assert ball is not None and math.dist(ball.centroid, c) < 1.0
    # A straight-edged piece of the same size has no arc of the ball's circle.
    square = np.zeros((110, 160), np.uint8)
    square[40:62, 46:66] = 255
    blobs = steps.find_blobs(square, region, 12)
    assert steps.ball_from_arc(blobs, r, (50.0, 50.0), 1.5, allowed) is None


def test_a_new_track_must_be_round(gmm):
    # A lit arrow insert of about a ball's area passes the area and box tests, not roundness.
    tr = BallTracker(gmm, geometry(), TrackerParams(kernel=3, acquire_stride=2))
    rng = np.random.default_rng(35)
    frame = scene(rng)
    arrow = np.array([[150, 90], [178, 104], [150, 118], [158, 104]], np.int32)
    cv2.fillPoly(frame, [arrow], (250, 250, 120))
    assert math.pi * RADIUS**2 * 0.55 < cv2.contourArea(arrow) < math.pi * RADIUS**2 * 1.8
    assert not tr.track(frame).found
    assert tr.track(scene(rng, ball=(150.0, 100.0))).found  # a ball there is taken


def test_a_new_ball_far_from_the_last_is_found_at_once(tracker):
    rng = np.random.default_rng(36)
    for k in range(3):
        assert tracker.track(scene(rng, ball=(100.0 + 4 * k, 120.0))).found
    # The ball drained and a new one is served across the table: no coasting frames.
    det = tracker.track(scene(rng, ball=(340.0, 60.0)))
    assert det.found and math.dist(det.uv, (340.0, 60.0)) < 1.0


def test_camera_shake_is_measured_and_taken_out(gmm):
    from pipeline.vision.illumination import GainCompensated

    model = GainCompensated(gmm)
    tr = BallTracker(model, geometry(), TrackerParams(kernel=3, acquire_stride=2))
    rng = np.random.default_rng(22)
    still = scene(rng, ball=(200.0, 120.0))
    # The camera moved: the whole picture is 2 px right and 1 px down.
    shaken = np.roll(still, (1, 2), axis=(0, 1))
    det = tr.track(shaken)
    assert model.shift == (2, 1)
    assert det.found and det.uv == pytest.approx((202.0, 121.0), abs=1.0)
    # Step 7 is not fooled by the moved edges either.
    assert det.flippers_up == {"left": False, "right": False}


def test_the_mog2_peer_runs_in_the_same_tracker(empty_frames):
    from pipeline.vision.peers import MOG2Background

    mog2 = MOG2Background((H, W, 3), history=100).prime(empty_frames[:30])
    fg = mog2.foreground(empty_frames[0], (10, 20, 30, 40))
    assert fg.shape == (40, 30)
    tr = BallTracker(mog2, geometry(), TrackerParams(kernel=3, acquire_stride=2))
    rng = np.random.default_rng(23)
    for k in range(3):
        det = tr.track(scene(rng, ball=(150.0 + 4 * k, 110.0)))
        assert det.found and det.uv == pytest.approx((150.0 + 4 * k, 110.0), abs=1.0)


# --- the fast paths: strided search, zone pixels, precomputed shadow intervals ----------


def test_strided_blobs_are_in_full_frame_pixels():
    binary = _disc((120, 160), (70.3, 50.6), 14.0)
    region = (40, 24, 160, 120)  # where this crop sits in the frame
    (full,) = steps.find_blobs(binary, region, 12)
    (grid,) = steps.find_blobs(np.ascontiguousarray(binary[::2, ::2]), region, 12, stride=2)
    assert grid.centroid == pytest.approx(full.centroid, abs=0.3)
    assert grid.area == pytest.approx(full.area, rel=0.1)
    assert grid.size == pytest.approx(full.size, abs=1.5)  # outline through pixel centres
    assert abs(grid.box[0] - full.box[0]) <= 2 and abs(grid.box[2] - full.box[2]) <= 3
    assert grid.contour[:, 0, 0].min() >= region[0] and grid.contour.max() < 300


def test_regions_snap_onto_the_stride_grid():
    assert steps.snap_region((13, 7, 30, 20), 4, (100, 100)) == (12, 4, 31, 23)
    assert steps.snap_region((-3, 90, 30, 20), 4, (100, 100)) == (0, 88, 27, 12)


def test_shadow_intervals_are_exactly_the_ratio_test():
    from pipeline.vision.illumination import shadow_bounds

    rng = np.random.default_rng(30)
    mean = rng.uniform(0, 255, (64, 64, 3)).astype(np.float32)
    mean[:8, :8] = 10.0  # no well-lit channel: a shadow where no brighter
    ((ref, lo, hi, _),) = shadow_bounds(mean, (0.2, 0.98))
    assert ref.dtype == np.uint8
    for value in (0, 3, 30, 60, 117, 200, 250):
        v = np.full(mean.shape, value, np.uint8)
        got = cv2.inRange(v, lo, hi) > 0
        lit = mean >= 25.0
        q = value / np.maximum(mean, 1.0)
        ok = np.where(lit, (q >= 0.2) & (q <= 0.98), value <= mean + 8.0).all(axis=2)
        assert np.array_equal(got, ok), value


def test_zone_pixels_and_strided_squares_read_as_the_dense_test(gmm):
    from pipeline.vision.illumination import GainCompensated

    model = GainCompensated(gmm)
    frame = np.roll(_gi(scene(np.random.default_rng(31), ball=(200.0, 120.0)), (0.9, 1, 1.1)),
                    (1, -1), axis=(0, 1))  # fmt: skip
    model.begin_frame(frame)
    assert model.shift == (-1, 1)
    dense = model.foreground(frame, (0, 0, W, H), shadows=False)
    ys, xs = np.nonzero(np.random.default_rng(32).random((H, W)) < 0.05)
    sampled = model.sampler(xs, ys).foreground(frame)
    assert np.array_equal(sampled, dense[ys, xs])
    region = (100, 60, 150, 120)  # on the stride-4 grid
    strided = model.coarse(4).region_foreground(frame, region)
    full = model.foreground(frame, region)
    assert np.array_equal(strided, full[::4, ::4])
    # The bare model (no GI compensation, as `rig` builds it from a saved background) too.
    assert np.array_equal(gmm.sampler(xs, ys).foreground(frame), gmm.foreground(frame)[ys, xs])
    full = gmm.foreground(frame, region)
    assert np.array_equal(gmm.coarse(4).region_foreground(frame, region), full[::4, ::4])


@pytest.mark.parametrize("covered, up", [(1.0, True), (0.8, True), (0.3, False), (0.0, False)])
def test_a_flipper_is_up_when_its_zone_is_foreground_along_its_length(covered, up):
    shape = geometry().flippers[0]
    ys, xs = np.nonzero(shape.zone)
    along = np.sort(ys if shape.box[1] > shape.box[0] else xs)
    fg = along[: int(covered * along.size)]  # a ball covers one end of the zone
    noise = along[:: max(1, along.size // 5)]  # and a few noise pixels all along it
    on = np.sort(np.concatenate([fg, noise])) if covered < 1 else fg
    assert steps.flipper_zone_is_up(on, shape) is up


def test_a_still_ball_that_casts_a_shadow_is_kept_a_ball_like_lamp_is_masked(gmm):
    from pipeline.vision.illumination import GainCompensated

    tr = BallTracker(GainCompensated(gmm), geometry(),
                     TrackerParams(kernel=3, acquire_stride=2, static_frames=2))  # fmt: skip
    rng = np.random.default_rng(33)

    def shadowed(ball):
        frame = scene(rng, ball=ball).astype(np.float32)
        yy, xx = np.mgrid[0:H, 0:W]
        d = np.hypot(xx - ball[0] - 6, yy - ball[1] - 4)
        ring = (d < 1.5 * RADIUS) & (np.hypot(xx - ball[0], yy - ball[1]) > RADIUS + 0.5)
        frame[ring] *= 0.5  # the ball's shadow, beside it
        return np.clip(frame, 0, 255).astype(np.uint8)

    for _ in range(5):  # a ball served onto the table, at rest: still the ball
        assert tr.track(shadowed((200.0, 120.0))).found
    assert not tr.dynamic.sticky
    tr.reset()
    lamp = (150.0, 80.0, RADIUS)  # a disc of the ball's size that casts no shadow
    found = [tr.track(scene(rng, extra=lamp)).found for _ in range(5)]
    assert found[:2] == [True, True] and not any(found[3:]) and tr.dynamic.sticky


def test_the_sparse_shadow_test_labels_as_the_dense_one(monkeypatch):
    from pipeline.vision import illumination

    rng = np.random.default_rng(34)
    off = rng.uniform(0, 255, (60, 80, 3)).astype(np.float32)
    lit = np.maximum(off, rng.uniform(0, 255, (60, 80, 3))).astype(np.float32)
    bounds = illumination.shadow_bounds([off, lit])
    image = (off * rng.uniform(0.1, 1.2, (60, 80, 1))).clip(0, 255).astype(np.uint8)
    for fraction in (0.05, 0.5):
        fg = np.where(rng.random((60, 80)) < fraction, np.uint8(255), np.uint8(0))
        monkeypatch.setattr(illumination, "_SPARSE_SHADOWS", 10**9)  # always dense
        dense = illumination.label_shadows(fg.copy(), image, bounds)
        monkeypatch.setattr(illumination, "_SPARSE_SHADOWS", 0)  # always sparse
        sparse = illumination.label_shadows(fg.copy(), image, bounds)
        assert (dense == 127).sum() > 20 and np.array_equal(dense, sparse)


def test_a_ball_at_the_search_squares_edge_is_measured_whole(gmm):
    """A bounce takes the ball out of the square its last velocity put ahead: where the
    part inside passes for the ball, it is looked for again around that part, whole."""
    from pipeline.vision.illumination import GainCompensated

    # (No circle fit: in this clean scene it alone would centre a cut ball from its arc.)
    params = TrackerParams(kernel=3, search_stride=4, circle_fit=False)
    tr = BallTracker(GainCompensated(gmm), geometry(), params)
    ball = (181.3, 121.7)
    frame = scene(np.random.default_rng(35), ball=ball)
    tr.model.begin_frame(frame)
    errors = []
    for inside in np.arange(0.7, 1.01, 0.05):  # the part of the ball's diameter inside
        x0 = int(round(ball[0] + RADIUS - inside * 2 * RADIUS))
        region = steps.snap_region((x0, 60, 120, 120), 4, (H, W))
        # Predicted further on than a strided find is believed (2 r): the full search decides.
        found, _, _ = tr._search(frame, region, None, (ball[0] + 3.5 * RADIUS, ball[1]))
        assert found is not None, inside
        errors.append(math.dist(found.centroid, ball))
    assert max(errors) < 0.5, np.round(errors, 2)


def _bat_mask(poly) -> np.ndarray:
    inside = np.zeros((H, W), np.uint8)
    cv2.fillPoly(inside, [np.round(poly).astype(np.int32)], 255)
    return inside


@pytest.mark.parametrize("fraction", [0.2, 0.4, 0.6, 0.8, 1.0])
def test_the_flipper_mask_reaches_as_far_as_the_bat_has_swung(fraction):
    pivot, rest, up = SWINGS["left"]
    shape = swinging("left")
    bat = _bat_mask(_bat(pivot, rest + fraction * (up - rest)))
    # What a frame shows beside the rest place: the bat, and stray pixels before it (noise,
    # the rest place's edge) on every point of one angle.
    seen = bat.copy()
    for x, y in shape.probe[shape.probe_angle == shape.probe_angle.min()]:
        seen[y, x] = 255
    reach = steps.flipper_reach(seen[shape.probe[:, 1], shape.probe[:, 0]] > 0, shape)
    mask = steps.flipper_mask((H, W), [shape], {"left": True}, 2, {"left": reach})
    assert np.mean(mask[bat > 0] == 0) > 0.99  # the bat is covered...
    full = steps.flipper_mask((H, W), [shape], {"left": True}, 2)
    # ...and the swing beyond it is open (when there is any), not masked as a whole.
    beyond = np.count_nonzero((full == 0) & (mask == 255))
    assert bool(beyond > 500) is (fraction <= 0.6), beyond
    assert steps.flipper_reach(np.zeros(len(shape.probe), bool), shape) == len(shape.sweep)


def test_a_ball_struck_by_a_bat_in_mid_swing_is_found(gmm):
    """A bat seen half-way up is striking the ball in front of it: masking the bat's whole
    swing hid most of that ball (8 of the 23 balls the tracking stage missed)."""
    pivot, rest, up = SWINGS["left"]
    a = rest + 0.4 * (up - rest)
    # The ball touches the bat's leading side, 0.7 of its length out.
    along, off = 49.0, 6.5 + RADIUS + 1.0
    d, n = np.array([math.cos(math.radians(a)), math.sin(math.radians(a))]), None
    n = np.array([d[1], -d[0]])  # towards the raised pose (angles decrease)
    ball = tuple(np.asarray(pivot) + along * d + off * n)
    frame = scene(np.random.default_rng(5), ball=ball, bats={"left": _bat(pivot, a)})
    geo = geometry()
    blind = replace(geo, flippers=[replace(f, probe_angle=f.probe_angle[:0]) for f in geo.flippers])
    for g, found in ((geo, True), (blind, False)):
        det = BallTracker(gmm, g, TrackerParams(kernel=3, acquire_stride=2)).track(frame)
        assert det.flippers_up["left"]
        assert bool(det.found and math.dist(det.uv, ball) < 1.5) is found, (det.uv, ball)


def test_a_ball_part_out_of_the_frame_is_found_by_its_arc_one_centred_out_is_not(gmm):
    """The table may run to the image's edge: a ball there is cut by it (3 of the tracking
    stage's misses, and a false find elsewhere after the cut ball was masked as clutter)."""
    geo = replace(geometry(), fixed_mask=np.full((H, W), 255, np.uint8))
    tr = BallTracker(gmm, geo, TrackerParams(kernel=3, acquire_stride=2))
    rng = np.random.default_rng(21)
    for u in (340.0, 352.0, 364.0, 376.0, 388.0):
        assert tr.track(scene(rng, ball=(u, 120.0))).found
    ball = (W - 1.0, 121.0)  # its centre a pixel in: nearly half of it out of the frame
    det = tr.track(scene(rng, ball=ball))
    assert det.found and math.dist(det.uv, ball) < 1.0, det
    det = tr.track(scene(rng, ball=(W + 3.0, 122.0)))  # its centre out: not visible
    assert not det.found, det


def test_a_ball_moving_into_a_masked_halo_it_touches_is_found(gmm):
    """Rule 4(a) masks a lit halo beside the ball; next frame the ball has moved into that
    box and touches the halo: what the box hid holds the ball's disc merged with the halo
    (2 of the tracking stage's misses). The square is searched each frame: a window around
    the ball alone would not read the halo, nor mask it."""
    tracker = BallTracker(gmm, geometry(), TrackerParams(kernel=3, acquire_stride=2,
                                                         window_first=False))  # fmt: skip
    rng = np.random.default_rng(31)
    halo = (236.0, 120.0, 12)
    for u in (170.0, 185.0, 200.0):
        det = tracker.track(scene(rng, ball=(u, 120.0), extra=halo))
        assert det.found and math.dist(det.uv, (u, 120.0)) < 1.0
    assert tracker.dynamic.covers((224, 108, 24, 24))  # the halo is masked as clutter
    ball = (224.0, 121.0)  # into the halo's box, over the halo's edge
    det = tracker.track(scene(rng, ball=ball, extra=halo))
    assert det.found and math.dist(det.uv, ball) < 1.5, det


def _distance(u: float, v: float) -> np.ndarray:
    """Each pixel's distance (H, W) from (u, v)."""
    yy, xx = np.mgrid[0:H, 0:W]
    return np.hypot(xx - u, yy - v)


def _ringed(u: float, v: float, inner: float, outer: float, bridges: int = 3) -> np.ndarray:
    """A binary with a disc of RADIUS at (u, v) inside a ring from ``inner`` to ``outer``
    px around it (centred a little off, as a cast shadow is), joined to it at ``bridges``
    places: what steps 1-4 see of a ball whose shadow over overlapping halos is foreground."""
    yy, xx = np.mgrid[0:H, 0:W]
    d = _distance(u, v)
    ring_d = _distance(u + 0.8, v + 0.6)
    out = (d <= RADIUS) | ((ring_d >= inner) & (ring_d <= outer))
    angle = np.arctan2(yy - v, xx - u)
    for k in range(bridges):
        a = 2 * math.pi * k / bridges + 0.4
        out |= (np.abs(np.angle(np.exp(1j * (angle - a)))) < 0.1) & (d <= inner + 3)
    return out.astype(np.uint8) * 255


def test_the_ball_in_a_ring_of_foreground_is_found_by_the_gaps_edges():
    region = (0, 0, W, H)
    ball = (200.4, 119.7)
    binary = _ringed(*ball, inner=RADIUS + 2.0, outer=RADIUS + 9.0)
    closed = steps.close_gaps(binary, 5)
    blobs = steps.find_blobs(closed, region, 4.0)
    # Step 5 joins the ball to its ring: one blob, not a ball, no disc on its outline.
    assert len(blobs) == 1 and not steps.is_ball(blobs[0], RADIUS)
    assert steps.ball_in_merged(closed, region, blobs, RADIUS, (201.0, 120.0), 1.5) is None
    found = steps.ball_in_ring(binary, region, RADIUS, (203.0, 118.0), 1.5)
    assert found is not None and math.dist(found.centroid, ball) < 0.5, found
    # A solid disc of the ring's size holds no ball's edge: none is made up.
    solid = (_distance(*ball) <= 18).astype(np.uint8) * 255
    assert steps.ball_in_ring(solid, region, RADIUS, ball, 1.5) is None


def test_a_tracked_ball_ringed_by_foreground_is_found(tracker, monkeypatch):
    """The ball's shadow over overlapping lamp halos reads as foreground around it (the
    tracking stage's misses 5885-5887): the ball stays tracked."""

    def frame(rng, ball, ringed):
        img = scene(rng, ball=ball)
        if ringed:  # the ring painted in the extra blob's colour, gaps and bridges kept
            ring = _ringed(*ball, inner=RADIUS + 3.0, outer=RADIUS + 8.0) > 0
            ring &= _distance(*ball) > RADIUS
            img[ring] = (250, 30, 250)
        return img

    def run(tr):
        rng = np.random.default_rng(41)
        for u in (150.0, 165.0, 180.0):
            assert tr.track(frame(rng, (u, 120.0), False)).found
        return tr.track(frame(rng, (195.0, 121.0), True))

    det = run(tracker)
    assert det.found and math.dist(det.uv, (195.0, 121.0)) < 1.5, det
    monkeypatch.setattr(steps, "ball_in_ring", lambda *a, **k: None)
    tracker.reset()
    det = run(tracker)
    assert not (det.found and math.dist(det.uv, (195.0, 121.0)) < 1.5), det


def test_a_cradled_ball_beside_the_raised_bat_is_acquired(profile):
    """A shot from the cradle starts with the ball at rest against the raised bat and no
    track yet: the bat's part the mask leaves merges with the ball, and only its disc finds
    it (it was missed for the first three frames of every cradled shot)."""
    from pipeline.camera.synthetic import SyntheticCameraParams
    from pipeline.playfield import load_playfield
    from rig.perception import SimCameraSpec, sim_tracker_path
    from rig.session import SimRig

    rim = profile.perception.rim_bias.model_copy(update={"correct": False})
    seeing = profile.perception.model_copy(update={"kind": "tracker", "rim_bias": rim})
    prof = profile.model_copy(update={"perception": seeing})
    camera = SyntheticCameraParams(width=1024, height=570).model_dump_json(exclude={"fps"})
    renderer, tracker = sim_tracker_path(SimCameraSpec("default", camera, 21, ""), prof)
    rig = SimRig(load_playfield("default"), prof, "sim", renderer, tracker)
    seen, errors = [], []

    class Watch:
        source = "tracker"

        def reset(self):
            tracker.reset()
            self.k = 0

        def measure(self, frame):
            m = tracker.measure(frame)
            self.k += 1
            if self.k <= 3 and frame.truth.ball_visible:
                seen.append(m.found)
                if m.found:
                    errors.append(math.dist(m.uv, frame.truth.ball_uv))
            return m

    for seed in range(4):
        rig.shot("cradled", None, seed, wrap=lambda p: Watch())
    assert sum(seen) >= len(seen) - 1  # at most one of the 12 first frames missed
    assert max(errors) < 0.3 * tracker.tracker.radius  # its disc, not the bat's blob
