"""Benchmark: particle detection and tracking per 640×480 frame vs ``trackpy.locate``.

* render: :meth:`Renderer.render` (the simulated rig's camera), per frame;
* ours, whole frame: :func:`magcarrier.vision.detect` without prediction;
* ours, with a prediction: the search window around the tracker's prediction
  (what the rig loop does every frame), and detection + tracker update;
* trackpy: ``trackpy.locate`` on the same grey frames (``invert=True`` for the dark
  particle, ``diameter`` the odd integer above the particle diameter, ``topn=1``:
  the feature of largest mass), accuracy and time.

Frames: default :class:`RenderConfig` (moderate noise σ = 3 grey levels, 25 debris,
meniscus shadows, uneven illumination), particle at seeded positions in the 3 mm ROI
(accuracy set), and along a smooth curve at 30 fps (tracking set).

Frames we did not draw, side by side with trackpy in the same run:

* trackpy-drawn brightfield particles (``trackpy.artificial.draw_features_brightfield``,
  640×480, radius 10.6 px, noise 5–30 levels): our whole-frame and windowed time, centre
  RMS and radius error against the drawn truth; trackpy's ``locate_brightfield_ring``
  (started 1 px from the truth) on the same frames;
* the real brightfield frames shipped in ``data/brightfield`` (skipped when absent):
  time, every particle found, centres against trackpy's ring fit, radius against the
  nominal 6.98 px and its frame-to-frame spread;
* the same frames changed in known ways (:mod:`magcarrier.vision.perturb`): shifted by
  sub-pixel amounts (centre move error, ours and trackpy's ring fit), with white noise or
  salt-and-pepper pixels (beads found, ours and trackpy's ``locate``), cut near a bead.
"""

from __future__ import annotations

import time
import warnings

import cv2
import numpy as np
import trackpy

from magcarrier.vision import detect
from magcarrier.vision.render import RenderConfig, Renderer
from magcarrier.vision.tracker import Tracker

ROI = 1.5e-3
NOISE_SIGMA = 25.0  # white noise added to the real frames, grey levels per pixel
IMPULSE_SHARE = 0.02  # share of their pixels set to 0 or 255


def _median_ms(fn, items) -> tuple[float, list]:
    out, ts = [], []
    for it in items:
        t0 = time.perf_counter()
        out.append(fn(it))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3), out


def _rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def _foreign(quick: bool) -> list[dict]:
    """Rows for trackpy-drawn and real brightfield frames."""
    import pandas as pd
    from trackpy.artificial import draw_features_brightfield

    from magcarrier.vision.detect import detect_all
    from magcarrier.vision.real_frames import (
        REAL_NOMINAL_RADIUS_PX,
        default_frames_dir,
        real_frames_study,
    )

    n, radius = (15 if quick else 100), 10.6
    rng = np.random.default_rng(13)
    frames, truth = [], []
    for _ in range(n):
        xy = rng.uniform([40, 40], [600, 440])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            frames.append(
                draw_features_brightfield(
                    (480, 640),
                    [(xy[1], xy[0])],
                    (radius, radius),
                    noise_level=int(rng.integers(5, 31)),
                )
            )
        truth.append(xy)
    truth = np.array(truth)
    detect(frames[0])
    full_ms, dets = _median_ms(detect, frames)
    offs = rng.normal(0, 3.0, (n, 2))
    win_ms, _ = _median_ms(lambda k: detect(frames[k], prediction=truth[k] + offs[k]), range(n))
    xy = np.array([[d.x, d.y] if d else [np.nan, np.nan] for d in dets])
    rad = np.array([d.radius if d else np.nan for d in dets])
    found = np.isfinite(rad)
    rms = _rms(xy[found] - truth[found])
    rad_err = np.abs(rad[found] / radius - 1)

    def tp_ring(k):
        seed = pd.DataFrame({"x": [truth[k, 0] + 0.7], "y": [truth[k, 1] - 0.7]})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return trackpy.locate_brightfield_ring(frames[k], 21, previous_coords=seed, processes=1)

    tp_ring(0)
    tp_ms, tp_out = _median_ms(tp_ring, range(n))
    tp_xy = np.array([[f["x"].iloc[0], f["y"].iloc[0]] if len(f) else [np.nan] * 2 for f in tp_out])
    tp_ok = np.all(np.isfinite(tp_xy), axis=1)
    tp_rms = _rms(tp_xy[tp_ok] - truth[tp_ok])
    tp_r = np.array([f["r"].iloc[0] if len(f) else np.nan for f in tp_out])
    rows = [
        {"metric": "trackpy-drawn brightfield: detect, whole 640x480 frame (median)", "value": full_ms,
         "unit": "ms", "target": "<= 1", "ok": full_ms <= 1.0,
         "note": f"{n} frames, radius {radius} px, noise 5-30; trackpy ring refine (1 particle, seeded) "
                 f"{tp_ms:.2f} ms, ratio {tp_ms / full_ms:.1f}x"},
        {"metric": "trackpy-drawn brightfield: detect, window around prediction (median)", "value": win_ms,
         "unit": "ms", "target": "<= 0.5", "ok": win_ms <= 0.5, "note": "prediction = truth + N(0, 3 px)"},
        {"metric": "trackpy-drawn brightfield: centre RMS (ours)", "value": rms, "unit": "px",
         "target": "<= 0.1", "ok": rms <= 0.1,
         "note": f"found {found.sum()}/{n}; trackpy ring fit RMS {tp_rms:.3f} px"},
        {"metric": "trackpy-drawn brightfield: max radius error (ours)", "value": float(rad_err.max()) * 100,
         "unit": "%", "target": "<= 5", "ok": float(rad_err.max()) <= 0.05,
         "note": f"median {np.median(rad_err) * 100:.2f} %; trackpy ring r median "
                 f"{(np.nanmedian(tp_r) / radius - 1) * 100:+.1f} % (its dark-ring radius)"},
    ]  # fmt: skip
    folder = default_frames_dir()
    real = real_frames_study(folder, limit=5 if quick else 0, reference=True)
    if not real.ran:
        rows.append({"metric": "real brightfield frames", "value": "skipped", "unit": "", "target": "",
                     "ok": None, "note": real.message})  # fmt: skip
        return rows
    from magcarrier.vision.real_frames import load_frames

    _, imgs = load_frames(folder, 5 if quick else 0)
    detect(imgs[0])
    r_full, _ = _median_ms(detect, imgs)
    r_all, _ = _median_ms(detect_all, imgs)
    pred = real.tracks[0]
    r_win, _ = _median_ms(lambda k: detect(imgs[k], prediction=pred[k] + 1.0), range(len(imgs)))
    off = np.linalg.norm(real.offsets(), axis=-1)  # ours − trackpy's own tracks, px
    off = off[np.isfinite(off)]
    rad = real.radii[np.isfinite(real.radii)]
    spread = float(np.nanmax(real.radius_spread()))
    med_rel = float(np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1)
    h, w = imgs[0].shape[:2]
    rows += [
        {"metric": f"real brightfield ({w}x{h}): detect, whole frame (median)", "value": r_full, "unit": "ms",
         "target": "<= 1", "ok": r_full <= 1.0,
         "note": f"detect_all (all {real.tracks.shape[0]} particles) {r_all:.2f} ms; window {r_win:.2f} ms"},
        {"metric": "real brightfield: every particle in every frame", "value": int(real.found_all),
         "unit": "bool", "target": "1", "ok": real.found_all,
         "note": f"{real.tracks.shape[0]} tracks x {real.tracks.shape[1]} frames; {real.losses} losses, "
                 f"{real.switches} switches"},
        {"metric": "real brightfield: centre vs trackpy locate (median distance)", "value": float(np.median(off)),
         "unit": "px", "target": "", "ok": None,
         "note": f"95th percentile {np.percentile(off, 95):.2f} px over {off.size} track-frames; an offset "
                 "between two detectors, not an accuracy (the static error is the vision report's "
                 "MSD-intercept row)"},
        {"metric": "real brightfield: median radius vs nominal 6.98 px", "value": med_rel * 100, "unit": "%",
         "target": "within ±10", "ok": abs(med_rel) <= 0.10,
         "note": f"per particle {', '.join(f'{v:.2f}' for v in np.nanmedian(real.radii, axis=1))} px; "
                 "(nominal from the frames' provenance)"},
        {"metric": "real brightfield: radius frame-to-frame spread (worst particle)", "value": spread * 100,
         "unit": "%", "target": "<= 3", "ok": spread <= 0.03, "note": "std / mean over the frames"},
    ]  # fmt: skip
    return rows


def _changed_real_frames(quick: bool) -> list[dict]:
    """Rows for the real frames changed in known ways (:mod:`magcarrier.vision.perturb`),
    ours and trackpy's on the same changed frames.

    * shifted by known sub-pixel amounts: how far each centre's move is from the shift
      (ours; trackpy's ``locate_brightfield_ring``, seeded by its ``locate``);
    * with white noise of σ 25 grey levels, or 2 % of the pixels at 0 or 255: the beads
      found within 3 px of where the unchanged frame has them, and the other detections
      (ours; trackpy's ``locate`` with the frames' diameter and minmass);
    * cut so that a bead's centre is 10 px (1.4 radii) from one edge, each side: found.
    """

    from magcarrier.vision.detect import detect_all
    from magcarrier.vision.perturb import cut_near, shifted, with_impulses, with_white_noise
    from magcarrier.vision.real_frames import (
        TRACKPY_DIAMETER,
        TRACKPY_MINMASS,
        default_frames_dir,
        load_frames,
    )

    _, frames = load_frames(default_frames_dir(), 3 if quick else 8)
    if not frames:
        return []

    def ours(f):
        return np.array([[d.x, d.y] for d in detect_all(f)]).reshape(-1, 2)

    def theirs(f):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return trackpy.locate(f, TRACKPY_DIAMETER, minmass=TRACKPY_MINMASS)[
                ["x", "y"]
            ].to_numpy()

    def ring(f):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            guess = trackpy.locate(f, TRACKPY_DIAMETER, minmass=TRACKPY_MINMASS)
            out = trackpy.locate_brightfield_ring(f, TRACKPY_DIAMETER, previous_coords=guess)
        return out[["x", "y"]].to_numpy()

    def moved(a, b, shift):  # each of a's points: distance of its move in b from the shift
        return [float(np.min(np.hypot(*(b - q - shift).T))) for q in a] if len(b) else []

    def found(ref, got):  # of ref's points, found within 3 px in got; got's others
        if not len(got):
            return 0, 0
        d = np.hypot(*(got[:, None] - ref[None]).transpose(2, 0, 1))
        return int(np.sum(d.min(axis=0) < 3)), int(np.sum(d.min(axis=1) >= 3))

    shifts = ((0.25, 0.0), (0.0, 0.5), (0.33, -0.41), (0.75, 0.2))
    e_ours, e_ring = [], []
    rng = np.random.default_rng(21)
    counts = {k: [0, 0, 0, 0, 0] for k in ("noise", "impulses")}  # total, ours, +ours, tp, +tp
    cut = [0, 0, 0]  # total, ours, trackpy
    for f in frames:
        c0, r0 = ours(f), ring(f)
        for sh in shifts:
            g = shifted(f, sh)
            e_ours += moved(c0, ours(g), sh)
            e_ring += moved(r0, ring(g), sh)
        for key, g in (
            ("noise", with_white_noise(f, NOISE_SIGMA, rng)),
            ("impulses", with_impulses(f, IMPULSE_SHARE, rng)),
        ):
            c = counts[key]
            a, b = found(c0, ours(g)), found(c0, theirs(g))
            c[0] += len(c0)
            c[1] += a[0]
            c[2] += a[1]
            c[3] += b[0]
            c[4] += b[1]
        for q in c0:
            for side in ("left", "top", "right", "bottom"):
                piece = cut_near(f, q, side, 10.0)
                if piece is None:
                    continue
                crop, off = piece
                cut[0] += 1
                cut[1] += found(q[None] - off, ours(crop))[0]
                cut[2] += found(q[None] - off, theirs(crop))[0]
    e_ours, e_ring = np.array(e_ours), np.array(e_ring)
    med = float(np.median(e_ours))
    rows = [
        {"metric": "real brightfield shifted by known sub-pixel amounts: centre move error (median)",
         "value": med, "unit": "px", "target": "<= 0.05", "ok": med <= 0.05,
         "note": f"{e_ours.size} bead-shifts over {len(frames)} frames, at most {e_ours.max():.3f} px; "
                 f"trackpy ring fit {np.median(e_ring):.3f} px (at most {e_ring.max():.3f}), "
                 f"ratio {med / max(float(np.median(e_ring)), 1e-9):.1f}x"},
    ]  # fmt: skip
    for key, what in (
        ("noise", f"white noise σ {NOISE_SIGMA:g} grey levels"),
        ("impulses", f"{IMPULSE_SHARE * 100:g} % salt-and-pepper pixels"),
    ):
        n, a, fa, b, fb = counts[key]
        rows.append(
            {"metric": f"real brightfield + {what}: beads found (ours)", "value": a / n * 100, "unit": "%",
             "target": ">= 90", "ok": a / n >= 0.9 and fa == 0,
             "note": f"{a}/{n}, {fa} other detections; trackpy locate {b}/{n}, {fb} other"}
        )  # fmt: skip
    rows.append(
        {"metric": "real brightfield cut 10 px (1.4 radii) from a bead: found (ours)",
         "value": cut[1] / max(cut[0], 1) * 100, "unit": "%", "target": "100",
         "ok": cut[1] == cut[0], "note": f"{cut[1]}/{cut[0]} bead-sides; trackpy locate {cut[2]}/{cut[0]}"}
    )  # fmt: skip
    return rows


def run(quick: bool = False) -> dict:
    n = 40 if quick else 300
    cfg = RenderConfig()
    rend = Renderer(cfg, 0)
    rng = np.random.default_rng(0)
    positions = rng.uniform(-ROI, ROI, (n, 2))
    # timed without keeping the frames (as the simulated camera does: keeping hundreds of
    # 0.9 MB frames times the page faults of fresh memory, not the renderer)
    render_ms, _ = _median_ms(lambda k: rend.render(positions[k], k)[1], range(n))
    rendered = [rend.render(positions[k], k) for k in range(n)]
    frames = [f for f, _ in rendered]
    truth = np.array([t.center_px for _, t in rendered])
    radius = rendered[0][1].radius_px
    detect(frames[0])  # warm-up

    full_ms, dets = _median_ms(detect, frames)
    found = np.array([d is not None for d in dets])
    xy = np.array([d.xy if d is not None else [np.nan, np.nan] for d in dets])
    rad = np.array([d.radius if d is not None else np.nan for d in dets])
    err = xy[found] - truth[found]
    rad_err = np.abs(rad[found] / radius - 1.0)
    offsets = rng.normal(0, 3.0, (n, 2))
    pred_ms, _ = _median_ms(lambda k: detect(frames[k], prediction=truth[k] + offsets[k]), range(n))

    # trackpy on the same grey frames
    greys = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    diam = int(2 * np.ceil(radius)) + 1

    def tp(g):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return trackpy.locate(g, diam, invert=True, topn=1, characterize=False)

    tp(greys[0])
    tp_ms, tp_out = _median_ms(tp, greys)
    tp_xy = np.array(
        [[f["x"].iloc[0], f["y"].iloc[0]] if len(f) else [np.nan, np.nan] for f in tp_out]
    )
    tp_found = np.all(np.isfinite(tp_xy), axis=1)
    tp_err = tp_xy[tp_found] - truth[tp_found]
    tp_hit = np.linalg.norm(tp_err, axis=1) < 3.0
    tp_rms = _rms(tp_err[tp_hit]) if tp_hit.any() else float("nan")

    # tracking: a smooth curve at 30 fps, detection in the predicted window + tracker update
    m = 60 if quick else 600
    t = np.arange(m) / 30.0
    curve = np.column_stack([1.2e-3 * np.sin(0.5 * t), 1.2e-3 * np.cos(0.37 * t)])
    seq = [rend.render(p, n + k) for k, p in enumerate(curve)]
    cal = cfg.calibration
    trk = Tracker()
    ts_det, ts_all, est_err = [], [], []
    for k, (img, tr) in enumerate(seq):
        t0 = time.perf_counter()
        pp = trk.predict_position(t[k])
        d = detect(img, prediction=None if pp is None else cal.to_pixels(pp))
        t1 = time.perf_counter()
        est = trk.update(t[k], None if d is None else cal.to_world(d.xy))
        t2 = time.perf_counter()
        ts_det.append(t1 - t0)
        ts_all.append(t2 - t0)
        est_err.append(est.position - tr.position)
    track_det_ms = float(np.median(ts_det) * 1e3)
    track_ms = float(np.median(ts_all) * 1e3)
    est_rms_um = _rms(np.array(est_err)[5:]) * 1e6

    rms_px = _rms(err)
    summary = [
        {
            "metric": "render per frame (median)",
            "value": render_ms,
            "unit": "ms",
            "target": "a few ms",
            "ok": render_ms <= 3.0,
            "note": "simulated rig camera",
        },
        {
            "metric": "detect, whole 640x480 frame (median)",
            "value": full_ms,
            "unit": "ms",
            "target": "<= 1",
            "ok": full_ms <= 1.0,
            "note": f"{n} frames",
        },
        {
            "metric": "detect, window around prediction (median)",
            "value": pred_ms,
            "unit": "ms",
            "target": "<= 0.5",
            "ok": pred_ms <= 0.5,
            "note": "prediction = truth + N(0, 3 px)",
        },
        {
            "metric": "detect + tracker update, 30 fps run (median)",
            "value": track_ms,
            "unit": "ms",
            "target": "<= 1.5",
            "ok": track_ms <= 1.5,
            "note": f"detect alone {track_det_ms:.3f} ms; {m} frames",
        },
        {
            "metric": "centre RMS error (ours)",
            "value": rms_px,
            "unit": "px",
            "target": "<= 0.1",
            "ok": rms_px <= 0.1,
            "note": f"found {found.sum()}/{n}; max {np.max(np.linalg.norm(err, axis=1)):.3f} px",
        },
        {
            "metric": "radius within 2 % (ours)",
            "value": float(np.mean(rad_err <= 0.02)) * 100,
            "unit": "% of frames",
            "target": ">= 95",
            "ok": float(np.mean(rad_err <= 0.02)) >= 0.95,
            "note": f"median |error| {np.median(rad_err) * 100:.2f} %",
        },
        {
            "metric": "trackpy.locate per frame (median)",
            "value": tp_ms,
            "unit": "ms",
            "target": "reference",
            "ok": None,
            "note": f"ours is {tp_ms / full_ms:.1f}x faster (whole frame)",
        },
        {
            "metric": "trackpy centre RMS error",
            "value": tp_rms,
            "unit": "px",
            "target": "reference",
            "ok": None,
            "note": f"largest-mass feature on the particle in {tp_hit.sum()}/{n} frames "
            f"(RMS over those); diameter={diam}",
        },
        {
            "metric": "tracker position RMS error, 30 fps run",
            "value": est_rms_um,
            "unit": "µm",
            "target": "—",
            "ok": None,
            "note": "after 5 frames of warm-up",
        },
    ]
    summary += _foreign(quick)
    summary += _changed_real_frames(quick)
    return {
        "summary": summary,
        "frames": n,
        "ratio_trackpy_over_ours": tp_ms / full_ms,
        "trackpy_version": trackpy.__version__,
        "opencv_version": cv2.__version__,
    }
