"""The learned ball detector (issue 26, deliverable 3): network, data, training, checkpoint."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from pydantic import ValidationError

from pipeline.camera.synthetic import SyntheticCameraParams
from pipeline.playfield import load_playfield
from pipeline.vision.learned import (
    HeatmapNet,
    LearnedDetector,
    LearnedModelError,
    NetSettings,
    downscale,
    full_to_input,
    gaussian_heatmap,
    input_to_full,
    load_detector,
    peak,
    save_detector,
)
from pipeline.vision.learned_data import RandomiseSettings, make_triplets
from pipeline.vision.learned_score import COLUMNS, chance, score, summarise
from pipeline.vision.learned_train import LearnedTrackerParams, train

SMALL = [(640, 356)]
NET = NetSettings(input_width=160, input_height=88, channels=(8, 16, 24), sigma_px=1.0)


@pytest.fixture(autouse=True)
def one_thread():
    # The machine is shared: one core per test process.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def pf():
    return load_playfield("default")


def test_network_shapes():
    net = HeatmapNet((8, 16, 24)).eval()
    with torch.inference_mode():
        out = net(torch.zeros(2, 9, 72, 128))
    assert out.shape == (2, 1, 72, 128)
    # Fully convolutional: any multiple of 8 (a training crop or a whole frame).
    with torch.inference_mode():
        assert net(torch.zeros(1, 9, 48, 48)).shape == (1, 1, 48, 48)
    with pytest.raises(ValidationError, match="multiple of 8"):
        NetSettings(input_width=250)
    with pytest.raises(ValidationError, match="crop 512 is larger than the input"):
        LearnedTrackerParams(crop=512)


def test_coordinates_and_heatmap_peak():
    # Pixel centres: frame pixels 0..3 of a 4x downscale are input pixel 0, centre 1.5.
    assert full_to_input((1.5, 1.5), (640, 352), (160, 88)) == pytest.approx([0.0, 0.0])
    uv = np.array([[123.4, 77.9], [0.0, 351.0]])
    back = input_to_full(full_to_input(uv, (640, 352), (160, 88)), (640, 352), (160, 88))
    np.testing.assert_allclose(back, uv, atol=1e-9)
    for u, v in [(40.3, 20.8), (10.0, 60.5), (100.71, 5.2)]:
        heat = gaussian_heatmap((u, v), (88, 160), 1.5)
        r, c = np.unravel_index(np.argmax(heat), heat.shape)
        assert (c, r) == (round(u), round(v))
        value, (pu, pv) = peak(heat, NetSettings(sigma_px=1.5).window)
        assert value == pytest.approx(1.0, abs=0.15)
        assert math.hypot(pu - u, pv - v) < 0.01
    assert not gaussian_heatmap(None, (88, 160), 1.5).any()
    assert not gaussian_heatmap((np.nan, np.nan), (88, 160), 1.5).any()


def test_dataset_truth_is_where_the_ball_is(pf):
    # A still scene but for the ball (no noise, GI, shake, shadow, glare, lamps, flips): the
    # per-pixel median of a sequence is the empty table, and what differs from it in the
    # middle frame of a triplet is the ball, at the triplet's truth.
    still = RandomiseSettings(
        sizes=SMALL, size_weights=None, fps=[50.0], exposure_s=(0.0005, 0.0005),
        noise_sigma=(0, 0), gi_amplitude=(0, 0), shake_px=(0, 0), lamp_duty=(0, 0),
        glare_strength=(0, 0), shadow_strength=(0, 0), ball_speed_mps=(1.5, 2.5),
        flip_rate=0.0, realistic_share=0.0, scenarios=(1, 0, 0, 0),
    )  # fmt: skip
    data = make_triplets(pf, SyntheticCameraParams(), still, NET.input_size, 6, 3, 10, seed=4)
    background = np.median(data.frames.astype(np.float32), axis=1)
    checked = 0
    for i in range(data.n_triplets):
        trip, uv = data.triplet(i)
        s, k = divmod(i, data.frames.shape[1] - 2)
        if not np.isfinite(uv).all():
            continue
        diff = np.abs(trip[1].astype(np.float32) - background[s]).max(axis=2)
        mask = diff > 12
        n, labels, stats, centres = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
        if n < 2:
            continue
        # The blob nearest the truth (a kicked bumper's flash is another one); one that is
        # not ball-sized (~pi 2.2^2 input px) touches something else: skipped.
        j = 1 + int(np.argmin(np.hypot(*(centres[1:] - uv).T)))
        if not 6 <= stats[j, cv2.CC_STAT_AREA] <= 40:
            continue
        centre = centres[j]
        assert np.hypot(*(centre - uv)) < 0.8, (i, centre, uv)
        mask = labels == j
        # The target's peak is the input pixel nearest the true centre, inside the blob.
        heat = gaussian_heatmap(uv, NET.input_size[::-1], NET.sigma_px)
        r, c = np.unravel_index(np.argmax(heat), heat.shape)
        assert (c, r) == (round(float(uv[0])), round(float(uv[1]))) and mask[r, c]
        # The truth is the middle frame's: the frames either side, whose ball is elsewhere
        # (more than a ball diameter away), show the table there.
        for side in (0, 2):
            other = data.uv[s, k + side]
            if not np.isfinite(other).all() or np.hypot(*(other - uv)) > 6:
                assert np.abs(trip[side].astype(np.float32) - background[s])[r, c].max() < 12
        checked += 1
    assert checked >= 10


def test_tiny_training_beats_chance(pf):
    """A few hundred steps on small synthetic triplets find the ball in held-out frames.

    Chance is measured on the same answers: scored against the truth of the other held-out
    sequences, they land on a ball ~0.1% of the time (guessing where balls usually are).
    Measured with these settings at seeds 3, 4, 5: recall 0.44, 0.37, 0.47; precision 0.36,
    0.34, 0.42; median error 1.9, 2.2, 1.7 px; chance <= 0.001 (held-out sessions: other
    seeds, other playfield prints). The floors sit under that spread (the training's last
    bits may differ between CPUs) and far above chance; an untrained network, or answers in
    the wrong pixels, score ~0."""
    r = RandomiseSettings(sizes=SMALL, size_weights=None, realistic_share=0.3)
    p = LearnedTrackerParams(
        seed=3, net=NET, randomise=r, steps=400, batch=16, crop=48, progress=False
    )
    data = make_triplets(pf, SyntheticCameraParams(), r, NET.input_size, 32, 4, 8, seed=3)
    detector, history = train(p, data, progress=False)
    assert history["curve"][-1]["loss"] < history["curve"][0]["loss"]
    rows = score(pf, SyntheticCameraParams(), r, detector, 16, 4, 8, seed=3)
    m, baseline = summarise(rows)["learned"], chance(rows)
    assert m["visible_frames"] >= 40
    assert m["recall"] >= 0.25 and m["precision"] >= 0.2, m
    assert m["recall"] >= 20 * baseline["recall"], (m, baseline)
    assert m["precision"] >= 20 * baseline["precision"], (m, baseline)
    assert m["median_error_px"] < 4.0, m


def test_chance_pairs_answers_with_other_sequences():
    # Three sequences of two frames; each answer exactly on its own ball.
    def rows(balls):
        out = []
        for s, (u, v) in enumerate(balls):
            for k in (1, 2):
                out.append({
                    "session": s, "sequence": s, "frame": k, "method": "learned",
                    "width": 640, "height": 356, "visible": True, "truth_u": u,
                    "truth_v": v, "found": True, "det_u": u + 0.5, "det_v": v,
                    "error_px": 0.5, "radius_px": 5.0, "ms": 1.0,
                })  # fmt: skip
        return pd.DataFrame(out, columns=COLUMNS)

    apart = rows([(100, 100), (300, 200), (500, 50)])
    assert summarise(apart)["learned"]["recall"] == 1.0
    assert chance(apart) == {"recall": 0.0, "precision": 0.0}
    # Balls always at one spot: guessing that spot is as good as looking.
    same = rows([(100, 100), (102, 100), (100, 103)])
    assert chance(same) == {"recall": 1.0, "precision": 1.0}
    with pytest.raises(ValueError, match="two or more"):
        chance(apart[apart["sequence"] == 0])


def _detector(seed=0, settings=NET):
    torch.manual_seed(seed)
    return LearnedDetector(HeatmapNet(settings.channels), settings)


def _frames(n=3, shape=(176, 320, 3), seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, shape, dtype=np.uint8) for _ in range(n)]


def test_checkpoint_round_trip(tmp_path):
    det = _detector(1)
    path = tmp_path / "model.pt"
    save_detector(path, det.net, det.settings, {"steps": 7})
    back = load_detector(path)
    assert back.settings == det.settings
    a, b, c = _frames()
    np.testing.assert_array_equal(back.heatmap(a, b, c), det.heatmap(a, b, c))
    assert load_detector(path, threshold=0.9).threshold == 0.9
    found, uv = back.detect_single(b)
    assert isinstance(found, bool) and (uv is None) != found


def _one_line(excinfo, *words):
    text = str(excinfo.value)
    assert "\n" not in text, text
    for w in words:
        assert w in text, text


def test_checkpoint_refuses_bad_files(tmp_path):
    det = _detector(2)
    path = tmp_path / "model.pt"
    save_detector(path, det.net, det.settings, {})
    bundle = torch.load(path, weights_only=True)

    # A weight changed after training (the file itself still a valid torch file).
    changed = dict(bundle, state_dict=dict(bundle["state_dict"]))
    w = changed["state_dict"]["e1.0.weight"].clone()
    w[0, 0, 0, 0] += 1.0
    changed["state_dict"]["e1.0.weight"] = w
    torch.save(changed, tmp_path / "changed.pt")
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "changed.pt")
    _one_line(e, "changed.pt", "SHA-256", "train it again")

    # Weights of another network than the settings say (digest consistent).
    other = _detector(3, NetSettings(channels=(8, 16, 32)))
    save_detector(tmp_path / "other.pt", other.net, det.settings, {})
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "other.pt")
    _one_line(e, "other.pt", "do not fit", "channels [8, 16, 24]")

    # Bytes flipped inside the file: unreadable or not the saved weights, never loaded.
    raw = bytearray(path.read_bytes())
    for at in (len(raw) // 2, len(raw) - 200):
        bad = raw.copy()
        bad[at : at + 8] = bytes(255 - x for x in bad[at : at + 8])
        (tmp_path / "flipped.pt").write_bytes(bytes(bad))
        with pytest.raises(LearnedModelError) as e:
            load_detector(tmp_path / "flipped.pt")
        _one_line(e, "flipped.pt")

    # Not a detector at all; a pickle that would run code; a file cut short; no file.
    torch.save({"a": torch.zeros(2)}, tmp_path / "other_kind.pt")
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "other_kind.pt")
    _one_line(e, "other_kind.pt", "not a learned ball detector")
    torch.save({"format": bundle["format"], "payload": _Evil()}, tmp_path / "evil.pt")
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "evil.pt")
    _one_line(e, "evil.pt")
    (tmp_path / "cut.pt").write_bytes(bytes(raw[: len(raw) // 3]))
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "cut.pt")
    _one_line(e, "cut.pt")
    with pytest.raises(LearnedModelError) as e:
        load_detector(tmp_path / "missing.pt")
    _one_line(e, "missing.pt", "no such checkpoint")


class _Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_detector_refuses_bad_frames():
    det = _detector()
    a, b, c = _frames()
    with pytest.raises(ValueError, match="different sizes"):
        det.detect(a, b, c[:100])
    with pytest.raises(ValueError, match=r"cur frame: expected an \(H, W, 3\) BGR image"):
        det.detect(a, b[..., 0], c)
    with pytest.raises(ValueError, match="uint8"):
        det.detect(a, b.astype(np.float32), c)


def test_stream_downscales_each_frame_once(monkeypatch):
    import pipeline.vision.learned as learned

    calls = []
    real = learned.downscale
    monkeypatch.setattr(learned, "downscale", lambda im, size: calls.append(1) or real(im, size))
    det = _detector()
    frames = _frames(5)
    for k in range(1, 4):
        det.detect(frames[k - 1], frames[k], frames[k + 1])
    assert len(calls) == 5
    # The area average keeps a block's mean: a 4x downscale of a constant image is constant.
    assert (downscale(np.full((352, 640, 3), 77, np.uint8), (160, 88)) == 77).all()


def test_stage_refuses_bad_params_and_writes_nothing(tmp_path, capsys):
    import yaml

    from stages import learned_tracker

    raw = yaml.safe_load(open("params.yaml"))
    raw["learned_tracker"]["crop"] = 512
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(raw))
    root = tmp_path / "root"
    rc = learned_tracker.main(["--params", str(tmp_path / "bad.yaml"), "--root", str(root)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert any("learned_tracker" in line and "crop 512" in line for line in err), err
    assert not root.exists()
