"""Tracker among several particles and debris: keeps the chosen one, reports losses and
switches; ParticleFollower (the rig loop's detector) keeps to the acquired particle."""

import cv2
import numpy as np
import pytest

from magcarrier.validation import ParameterError
from magcarrier.vision.detect import DetectorParams
from magcarrier.vision.tracker import ParticleFollower, Tracker, TrackerParams

FPS = 30.0
PX = 7e-6  # m/px


def _path(n, v=(60e-6, 20e-6), start=(0.0, 0.0)):
    t = np.arange(n) / FPS
    return t, np.column_stack([start[0] + v[0] * t, start[1] + v[1] * t])


def test_update_many_keeps_the_particle_when_another_passes_close():
    rng = np.random.default_rng(0)
    t, a = _path(150)
    # a second particle crossing the first one's path, 40 µm away at closest approach
    b = np.column_stack([a[:, 0] + 40e-6, a[:, 1][::-1] - a[75, 1] + a[:, 1][75]])
    trk = Tracker(TrackerParams(measurement_std=1e-6))
    used = []
    for k in range(t.size):
        cands = np.vstack([b[k], a[k]]) + rng.normal(0, 1e-6, (2, 2))
        if k % 7 == 3:  # debris specks around
            cands = np.vstack([cands, a[k] + rng.uniform(-300e-6, 300e-6, (3, 2))])
        est, j = trk.update_many(t[k], cands if k else cands[1:2])
        used.append(j)
        if k > 5:
            assert np.linalg.norm(est.position - a[k]) < 5e-6
    assert all(j == (0 if k == 0 else 1) for k, j in enumerate(used) if j is not None)
    assert trk.switches == 0 and trk.losses == 0


def test_intruder_outside_the_gate_cannot_take_over_while_coasting():
    t, a = _path(60)
    trk = Tracker(TrackerParams(measurement_std=1e-6, max_misses=10))
    for k in range(30):
        trk.update_many(t[k], a[k : k + 1])
    # the particle disappears; another one sits 150 µm away
    for k in range(30, 38):
        est, j = trk.update_many(t[k], [a[k] + [150e-6, 0.0]])
        assert j is None and est.status == "coasting"
    est, j = trk.update_many(t[38], [a[38] + [150e-6, 0.0], a[38]])
    assert j == 1 and est.accepted


def test_loss_and_switch_are_reported():
    t, a = _path(80)
    trk = Tracker(TrackerParams(measurement_std=1e-6, max_misses=3))
    for k in range(20):
        trk.update_many(t[k], a[k : k + 1])
    for k in range(20, 25):
        est, _ = trk.update_many(t[k], None)
    assert est.status == "lost" and trk.losses == 1
    far = a[25] + [500e-6, 0.0]
    est, j = trk.update_many(t[25], [far])
    assert j == 0 and est.switched and trk.switches == 1
    # a re-acquisition where the lost track was heading is not a switch
    trk2 = Tracker(TrackerParams(measurement_std=1e-6, max_misses=3))
    for k in range(20):
        trk2.update(t[k], a[k])
    for k in range(20, 25):
        trk2.update(t[k], None)
    est2 = trk2.update(t[25], a[25])
    assert not est2.switched and trk2.switches == 0 and trk2.losses == 1


def test_in_gate_counts_ambiguous_frames():
    t, a = _path(20)
    trk = Tracker(TrackerParams(measurement_std=2e-6))
    for k in range(10):
        trk.update(t[k], a[k])
    est, j = trk.update_many(t[10], [a[10] + [3e-6, 0.0], a[10] - [1e-6, 0.0]])
    assert est.in_gate == 2 and j == 1


def test_gate_distances_validate_and_nan_when_lost():
    trk = Tracker()
    assert np.all(np.isnan(trk.gate_distances(0.0, [[0.0, 0.0]])))
    with pytest.raises(ParameterError, match="candidates"):
        trk.gate_distances(0.0, [[np.nan, 0.0]])


def _frame(particles, debris=(), shape=(480, 640), seed=0):
    """Grey frame with dark blurred disks ``(x, y, r)`` and small debris ``(x, y)``."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, 170.0)
    scale = 8
    big = np.zeros((shape[0] * scale, shape[1] * scale), np.uint8)
    for x, y, r in particles:
        cv2.circle(
            big, (round((x + 0.5) * scale), round((y + 0.5) * scale)), round(r * scale), 255, -1
        )
    for x, y in debris:
        cv2.circle(big, (round((x + 0.5) * scale), round((y + 0.5) * scale)), 2 * scale, 255, -1)
    cover = cv2.resize(big, (shape[1], shape[0]), interpolation=cv2.INTER_AREA) / 255.0
    img -= 90.0 * cv2.GaussianBlur(cover, (0, 0), 0.7)
    return (img + rng.normal(0, 2.0, shape)).clip(0, 255).astype(np.uint8)


@pytest.mark.slow
def test_follower_keeps_to_its_particle_when_a_second_bead_enters_the_view():
    follow = ParticleFollower(DetectorParams(search_radius_px=30.0))
    trk = Tracker(TrackerParams(measurement_std=0.2 * PX, accel_std=1e-3))
    n = 60
    ours = np.column_stack([np.linspace(200, 320, n), np.linspace(240, 250, n)])
    # an intruder of the same size comes in from the right and passes 25 px away (an edge
    # gap of 11 px; closer beads merge in the segmentation, a known limit)
    other = np.column_stack([np.linspace(640 - 20, 150, n), np.linspace(269, 275, n)])
    larger = np.column_stack([np.linspace(260, 300, n), np.linspace(205, 208, n)])  # 1.8x bead
    for k in range(n):
        img = _frame([(*ours[k], 7.0), (*other[k], 7.0), (*larger[k], 12.6)],
                     debris=[(ours[k, 0] + 12, ours[k, 1] - 12)], seed=k)  # fmt: skip
        t = k / FPS
        pp = trk.predict_position(t)
        det = follow(img, None if pp is None else pp / PX)
        if k == 0:
            # acquisition picks the best-quality candidate: put ours first by starting alone
            follow.reset()
            det = follow(_frame([(*ours[0], 7.0)], seed=99), None)
        assert det is not None, k
        est = trk.update(t, det.xy * PX)
        assert np.hypot(det.x - ours[k, 0], det.y - ours[k, 1]) < 0.5, k
        assert est.accepted
    assert trk.switches == 0 and trk.losses == 0


def test_follower_returns_none_without_a_compatible_particle():
    follow = ParticleFollower()
    assert follow(_frame([(300.0, 200.0, 7.0)]), None) is not None
    # only a much larger bead left: not the followed particle
    assert follow(_frame([(300.0, 200.0, 14.0)]), (300.0, 200.0)) is None
    assert follow.candidates == []


def test_follower_bad_tolerance():
    with pytest.raises(ParameterError, match="radius_tolerance"):
        ParticleFollower(radius_tolerance=0.0)


def test_warm_up_detects_without_following():
    follow = ParticleFollower()
    follow.warm_up()
    assert follow.target is None and follow.candidates == []
    assert follow(_frame([(300.0, 200.0, 7.0)]), None) is not None  # then follows as before
