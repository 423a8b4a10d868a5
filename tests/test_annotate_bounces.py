"""The bounce-event fit on synthetic observations from known drag flights.

(annotate.layout, .trajectory, .initial, .fit, .selection and the sphere image of
hitme.camera.)
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from annotate_synth import drag_throw, limb_image, observe, tilted_camera

from annotate import selection
from annotate.fit import LOCAL_BIAS_HEIGHT_M, FitProblem
from annotate.fitconfig import FitConfig
from annotate.initial import initial_bounces, initial_params
from annotate.layout import ParamLayout
from annotate.robust import fit_robust
from annotate.selection import add_missed_bounce, fit_throw, prune_spurious_bounce
from annotate.throws import Track, usable_frames
from annotate.trajectory import trajectory
from hitme.ballistics import flight_position
from hitme.camera import CameraModel
from hitme.sphere_image import polygon_centroid


def test_sphere_image_matches_limb_fit():
    cam = tilted_camera()
    X = np.array([[0.3, 0.4, 0.085], [3.7, 3.6, 1.0], [2.0, 2.0, 0.5]])
    uv, r = cam.sphere_image(X, 0.085)
    uv_ref, r_ref = limb_image(cam, X, 0.085)
    assert np.abs(uv - uv_ref).max() < 0.05
    assert np.abs(r - r_ref).max() < 0.05 * r_ref.max()
    # and the ellipse centre is not the projection of the centre far off the axis
    assert np.abs(cam.project(X) - uv_ref).max() > 0.05


def test_sphere_image_through_a_wide_lens_is_the_exact_outline():
    # The action camera's lens (k1 -0.18): the distortion scales the outline by its local
    # magnification, unlike in and across the radial plane, so the distorted image of the
    # undistorted ellipse's centre, and its undistorted minor axis, miss the outline
    # (erratum 19); the model is the exact outline's centroid and smaller semi-axis.
    cam = tilted_camera(f=1050.0, dist=(-0.18, 0.05, 0.0008, -0.0006, 0.0))
    pixels = np.array([[80.0, 80.0], [1840.0, 90.0], [70.0, 1000.0], [1850.0, 1010.0],
                       [960.0, 540.0], [400.0, 700.0]])
    X = np.vstack([cam.pixels_to_plane(pixels, z) for z in (0.085, 0.9)])
    uv, r = cam.sphere_image(X, 0.085)
    outlines = [cam.sphere_outline_px(cam.grid_to_camera(x[None])[0], 0.085, 4000) for x in X]
    centroid = np.array([polygon_centroid(o) for o in outlines])
    minor = np.array([min(cv2.fitEllipse(o.astype(np.float32))[1]) / 2 for o in outlines])
    assert np.linalg.norm(uv - centroid, axis=1).max() < 0.003
    np.testing.assert_allclose(r, minor, rtol=2e-4)
    # What that corrects: the closed form through the lens was off by a tenth of a pixel
    # and by up to 17 % in radius.
    closed, closed_r = _bench_sphere_image().closed_form(cam, X, 0.085)
    assert np.linalg.norm(closed - centroid, axis=1).max() > 0.1
    assert np.abs(closed_r / minor - 1).max() > 0.15


def _bench_sphere_image():
    """``benchmarks/bench_sphere_image.py``, the home of the closed form it is compared with."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import bench_sphere_image
    finally:
        sys.path.pop(0)
    return bench_sphere_image


def test_drag_free_flight_is_eq10():
    p = np.array([0.1, 0.5, 0.5, 0.9, 1.5, 1.1, 0, 0, -3, 0.5, 0.2, 3.0, 0.0, 1.0])
    t = np.linspace(0.1, 0.9, 9)
    x = trajectory(p, ParamLayout(2), t, FitConfig())
    ref = flight_position([0.5, 0.5, 0.085], [1.5, 1.1, 0.085], 0.8, t - 0.1)
    np.testing.assert_allclose(x, ref, atol=1e-12)


def test_drag_term_matches_integrated_flight():
    rng = np.random.default_rng(3)
    events, pos, t_end = drag_throw(rng, n_bounces=2, tail_s=0.0)
    t = np.linspace(events[0, 0], events[1, 0], 50)
    lay = ParamLayout(2)
    p = lay.pack(events, np.zeros(3), np.zeros(3), 0.02134, 1.0)
    x = trajectory(p, lay, t, FitConfig())
    assert np.abs(x - pos(t)).max() < 2e-4  # first order in drag: well under a millimetre
    x0 = trajectory(p, lay, t, FitConfig(), kappa=0.0)
    assert np.abs(x0 - pos(t)).max() > 1e-3  # and drag matters at the millimetre level


@pytest.mark.parametrize("seed", [0, 1])
def test_recovers_bounces_to_sub_millimetre(seed):
    rng = np.random.default_rng(seed)
    cam = tilted_camera()
    events, pos, t_end = drag_throw(rng)
    track = observe(cam, pos, t_end, rng)
    fit = fit_throw(track, cam, FitConfig(exposure_s=1 / 60))
    assert len(fit.t_s) == 3
    assert np.abs(fit.t_s - events[:, 0]).max() < 2e-3
    assert np.abs(fit.xy_m - events[:, 1:]).max() < 3e-3
    assert abs(fit.drag_per_m - 0.02134) < 0.01


def test_release_from_hand_is_not_a_bounce():
    rng = np.random.default_rng(5)
    cam = tilted_camera()
    events, pos, t_end = drag_throw(rng)
    track = observe(cam, pos, t_end, rng)
    # The hand holds the ball at its release point for 9 frames before t = 0.02 s.
    held_t = 0.02 - np.arange(9, 0, -1) / 30
    held_uv = np.repeat(cam.sphere_image(pos([0.0]), 0.085)[0], 9, axis=0)
    tr = Track(np.r_[held_t, track.t_s], np.r_[held_uv + rng.normal(0, 0.3, (9, 2)), track.uv_px],
               np.r_[np.full(9, track.r_px[0]), track.r_px], np.arange(len(track.t_s) + 9))
    fit = fit_throw(tr, cam, FitConfig(exposure_s=1 / 60))
    assert len(fit.t_s) == 3
    assert np.abs(fit.t_s - events[:, 0]).max() < 2e-3
    assert not fit.inliers[:8].any()  # the held frames are not flight
    assert abs(fit.release_t_s - 0.02) < 0.1


def test_a_held_ball_whose_detection_jumps_back_and_forth_is_dropped():
    """The hold of the phone preset's seed 15: the held ball's detection jumps ~3 px and back
    every other pair of frames (more than a still step), so no run of still steps formed,
    the hold stayed in the throw, and its fit collapsed to one bounce 0.24 s off. Frames
    that stay within 4 px of the hold's median place are held too."""
    rng = np.random.default_rng(5)
    cam = tilted_camera()
    events, pos, t_end = drag_throw(rng)
    track = observe(cam, pos, t_end, rng)
    held_t = 0.02 - np.arange(9, 0, -1) / 30
    jump = np.array([[0, 0], [0, 0], [-2.5, 1.5], [-2.5, 1.5]] * 2 + [[0, 0]], dtype=float)
    held_uv = cam.sphere_image(pos([0.0]), 0.085)[0] + jump + rng.normal(0, 0.2, (9, 2))
    tr = Track(np.r_[held_t, track.t_s], np.r_[held_uv, track.uv_px],
               np.r_[np.full(9, track.r_px[0]), track.r_px], np.arange(len(track.t_s) + 9))
    steps = np.linalg.norm(np.diff(held_uv, axis=0), axis=1)
    assert (steps > 2.0).sum() >= 3  # no three still steps in a row
    sub, n_held, kept = usable_frames(tr)
    assert n_held == 9
    assert not kept[:9].any() and kept[9:].all()
    fit = fit_throw(tr, cam, FitConfig(exposure_s=1 / 60))
    assert len(fit.t_s) == 3
    assert np.abs(fit.t_s - events[:, 0]).max() < 2e-3


def test_covariance_matches_monte_carlo():
    """The reported sigmas match the scatter of repeated noisy fits of one flight."""
    cam = tilted_camera()
    events, pos, t_end = drag_throw(np.random.default_rng(11), n_bounces=2)
    errs, sig = [], []
    for s in range(24):
        rng = np.random.default_rng(100 + s)
        fit = fit_throw(observe(cam, pos, t_end, rng, exposure=0.0),
                        cam, FitConfig(exposure_s=0.0).without_allowances())
        assert len(fit.t_s) == 2
        errs.append(np.c_[fit.t_s - events[:, 0], fit.xy_m - events[:, 1:]])
        sig.append(np.sqrt(np.array([np.diag(c) for c in fit.covariance])))
    errs, sig = np.array(errs), np.array(sig)
    ratio = errs.std(axis=0) / sig.mean(axis=0)  # (2 bounces, 3 components)
    assert np.all(ratio > 0.5) and np.all(ratio < 1.6), ratio
    z = np.abs(errs / sig)
    assert 0.85 < (z < 2).mean() <= 1.0


def test_sphere_image_jacobian_matches_central_differences():
    # Strong distortion (k1..k3, p1, p2), points at the image edge and on the optical axis.
    K = np.array([[1100.0, 0, 960], [0, 1100.0, 540], [0, 0, 1]])
    cam = CameraModel(K, np.array([-0.3, 0.1, 0.002, -0.002, -0.01]), 1920, 1080,
                      rvec=np.array([np.pi, 0.0, 0.0]), tvec=np.array([-2.0, 2.0, 4.0]))
    axis = cam.pixels_to_plane(np.array([[960.0, 540.0]]), 0.5)[0]
    edge = cam.pixels_to_plane(np.array([[60.0, 1000.0], [1880.0, 40.0]]), 0.3)
    X = np.vstack([axis, edge, [[2.0, 2.0, 0.085], [1.0, 3.0, 1.2]]])
    uv, r, duv, dr = cam.sphere_image_jacobian(X, 0.085)
    uv0, r0 = cam.sphere_image(X, 0.085)
    np.testing.assert_allclose(uv, uv0, atol=1e-9)
    np.testing.assert_allclose(r, r0, atol=1e-9)
    h = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        up, rp = cam.sphere_image(X + e, 0.085)
        um, rm = cam.sphere_image(X - e, 0.085)
        np.testing.assert_allclose(duv[:, :, a], (up - um) / (2 * h), rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(dr[:, a], (rp - rm) / (2 * h), rtol=1e-5, atol=1e-4)


def _two_of_three():
    """A three-bounce throw's usable frames and its fit with only the first two bounces."""
    rng = np.random.default_rng(0)
    cam = tilted_camera()
    events, pos, t_end = drag_throw(rng)
    track, _, _ = usable_frames(observe(cam, pos, t_end, rng))
    cfg = FitConfig(exposure_s=1 / 60)
    return cam, cfg, events, track


def test_add_missed_bounce_inserts_the_last_bounce():
    cam, cfg, events, track = _two_of_three()
    idx = [int(np.argmin(np.abs(track.t_s - t))) for t in events[:2, 0]]
    two = FitProblem(track, cam, cfg, 2)
    more = add_missed_bounce(two, fit_robust(two, initial_params(track, idx, cam, cfg)))
    assert more is not None
    problem, sol = more
    assert problem.n_bounces == 3
    ev = problem.full.unpack(sol.params).events
    assert np.abs(ev[:, 0] - events[:, 0]).max() < 2e-3
    assert np.abs(ev[:, 1:] - events[:, 1:]).max() < 3e-3
    # ... and with every bounce there, none is added.
    assert add_missed_bounce(problem, sol) is None


def test_prune_drops_a_duplicate_contact():
    cam, cfg, events, track = _two_of_three()
    idx = [int(np.argmin(np.abs(track.t_s - t))) for t in events[:, 0]]
    ev, v_in, v_out, kappa, rho = ParamLayout(3).unpack(initial_params(track, idx, cam, cfg))
    # A second candidate 40 ms after the real second bounce: closer than any flight.
    four = FitProblem(track, cam, cfg, 4)
    p4 = four.full.pack(np.insert(ev, 2, ev[1] + [0.04, 0.0, 0.0], axis=0), v_in, v_out, kappa, rho)
    fewer, removal_dchi2, note = prune_spurious_bounce(four, fit_robust(four, p4))
    assert fewer is not None and "spurious" in note
    problem, sol = fewer
    assert problem.n_bounces == 3 and removal_dchi2.shape == (4,)
    ev3 = problem.full.unpack(sol.params).events
    assert np.abs(ev3[:, 0] - events[:, 0]).max() < 2e-3
    # The real bounces pay for themselves: nothing more to prune.
    assert prune_spurious_bounce(problem, sol)[0] is None


def test_param_layout_names_every_parameter():
    lay = ParamLayout(3)
    p = np.arange(float(lay.size))
    ev, v_in, v_out, kappa, rho = lay.unpack(p)
    assert ev.shape == (3, 3) and ev[2, 0] == p[lay.times][2]
    assert v_in.tolist() == p[9:12].tolist() and v_out.tolist() == p[12:15].tolist()
    assert (kappa, rho) == (15.0, 16.0)
    free = ParamLayout(3, fit_drag=False)
    assert free.kappa is None and free.size == lay.size - 1
    assert free.unpack(free.from_full(p), kappa=0.5).kappa == 0.5
    with pytest.raises(ValueError, match=r"shape \(17,\)"):
        lay.unpack(p[:-1])
    with pytest.raises(ValueError, match="at least one bounce"):
        ParamLayout(0)


def _locally_biased(track: Track, pos, events, rng, size_px: float) -> Track:
    """``track`` with each bounce's own constant centroid bias on the frames low over the
    floor nearest to it (what the simulated footage's detections show, 0.25 px)."""
    z = pos(track.t_s)[:, 2]
    nearest = np.argmin(np.abs(track.t_s[:, None] - events[None, :, 0]), axis=1)
    uv = track.uv_px.copy()
    for k in range(len(events)):
        low = (nearest == k) & (z - 0.085 < LOCAL_BIAS_HEIGHT_M)
        uv[low] += rng.normal(0.0, size_px, 2)
    return Track(track.t_s, uv, track.r_px, track.frame)


def test_consecutive_bounces_sigma_covers_each_bounces_own_bias():
    """With a bias of its own at each bounce, the differences of consecutive bounces (a
    flight's velocity) stay within their sigma from the joint covariance; without the local
    bias term in the covariance they do not (the throw-wide bias patterns make the bounces'
    errors look alike)."""
    cam = tilted_camera()
    events, pos, t_end = drag_throw(np.random.default_rng(11), n_bounces=3)
    z = {0.25: [], 0.0: []}
    for s in range(12):
        rng = np.random.default_rng(200 + s)
        track = _locally_biased(observe(cam, pos, t_end, rng, exposure=0.0), pos, events, rng,
                                0.25)
        for local in z:
            fit = fit_throw(track, cam, FitConfig(exposure_s=0.0, local_bias_px=local))
            lay = fit.layout
            err = np.c_[fit.t_s - events[:, 0], fit.xy_m - events[:, 1:]]
            for k in range(lay.n_bounces - 1):
                a, b = lay.event(k), lay.event(k + 1)
                C = fit.param_cov
                var = np.diag(C[a, a] + C[b, b] - C[a, b] - C[b, a])
                z[local].append((err[k + 1] - err[k])[1:] / np.sqrt(var[1:]))
    within = {k: float(np.mean(np.abs(np.array(v)) < 2)) for k, v in z.items()}
    assert within[0.25] >= 0.9, within
    assert within[0.0] < 0.8, within


_CROSSING = selection._floor_crossing


def _two_of_three_bounces(seed: int, tail_s: float):
    """A synthetic throw of three bounces (``tail_s`` of frames after the last) fitted with
    its first two: ``(events, track, problem, solution)``."""
    rng = np.random.default_rng(seed)
    cam, cfg = tilted_camera(), FitConfig()
    events, pos, t_end = drag_throw(rng, n_bounces=3, tail_s=tail_s)
    track, _, _ = usable_frames(observe(cam, pos, t_end, rng))
    idx = initial_bounces(track, cam, cfg)
    problem = FitProblem(track, cam, cfg, 2)
    return events, track, problem, fit_robust(problem, initial_params(track, idx[:2], cam, cfg))


def _inserted_late(seed: int, late_s: float, starts: int, monkeypatch) -> float | None:
    """The error (s) of the third bounce of a synthetic throw inserted into its two-bounce
    fit from a floor crossing ``late_s`` late, with ``starts`` starting times; None if not
    inserted."""
    monkeypatch.setattr(selection, "_floor_crossing",
                        lambda problem, p, early_s=0.0: _CROSSING(problem, p, early_s - late_s))
    monkeypatch.setattr(selection, "INSERT_STARTS", starts)
    events, track, problem, sol = _two_of_three_bounces(seed, 0.10)
    out = selection.add_missed_bounce(problem, sol)
    if out is None:
        return None
    bigger, sol2 = out
    return float(sol2.params[bigger.full.times][-1] - events[2, 0])


LATE_STARTS = [(44, 0.08), (44, 0.12), (51, 0.12)]
"""Synthetic throws (seed, how late their floor crossing is made, s) whose missed last bounce
a single start loses, solved again with the new arc's frames in or not (of 80 seeds each,
when these were chosen)."""

TRIMMED_ARCS = [(11, 0.08), (73, 0.08)] + [(seed, 0.12) for seed in
                                            (7, 10, 18, 19, 23, 28, 34, 38, 55, 66, 70)]
"""Synthetic throws whose missed last bounce a single start lost or left more than 4 ms off
when these were chosen (of 80 seeds each), most of them by trimming its arc's frames; which
of them it loses moves with the fit's numerics."""


def test_a_missed_last_bounce_started_late_is_still_found(monkeypatch):
    # The free arc that reaches past a missed last bounce was fitted over the frames beyond
    # it too, so it crosses the floor late (50 ms on the hd benchmark's seed 4); from there
    # alone the fit may trim those frames and keep the bounce late, or not insert it. Which
    # throws a single start loses moves with the fit's numerics; more starts find more.
    def found(starts):
        errors = [_inserted_late(seed, late_s, starts, monkeypatch) for seed, late_s in LATE_STARTS]
        return sum(e is not None and abs(e) < 0.002 for e in errors), errors

    many, errors = found(selection.INSERT_STARTS)
    one, single = found(1)
    assert many >= len(LATE_STARTS) - 1 and many > one, (errors, single)


def test_a_start_that_trims_the_new_arc_is_solved_again_with_its_frames_in(monkeypatch):
    # The soft-L1 stage can settle on a bounce late enough to trim the new arc's few frames
    # (hd seed 4: three frames after the last bounce, every start 57 ms late); one plain
    # solve with them in, before any trimming, finds it. Of the throws one start loses
    # without that solve, it finds most.
    plain = selection.fit_robust
    monkeypatch.setattr(selection, "fit_robust",
                        lambda problem, p0, keep=None: plain(problem, p0))
    alone = [_inserted_late(seed, late_s, 1, monkeypatch) for seed, late_s in TRIMMED_ARCS]
    lost = [case for case, e in zip(TRIMMED_ARCS, alone, strict=True)
            if e is None or abs(e) > 0.004]
    assert len(lost) >= 3, alone
    monkeypatch.setattr(selection, "fit_robust", plain)
    again = [_inserted_late(seed, late_s, 1, monkeypatch) for seed, late_s in lost]
    assert sum(e is not None and abs(e) < 0.002 for e in again) >= len(lost) / 2, (lost, again)


def test_a_track_ending_in_trimmed_frames_gets_its_missed_bounce(monkeypatch):
    # Fitted without the frames beyond a missed last bounce, the free arc may stay above the
    # floor to the end (phoneglobal seed 12 of the benchmark): the bounce is started between
    # the last inlier and the trimmed frames after it instead.
    monkeypatch.setattr(selection, "_floor_crossing", lambda problem, p, early_s=0.0: None)
    events, track, problem, sol = _two_of_three_bounces(3, 0.12)
    trimmed = replace(sol, inliers=sol.inliers & (track.t_s < events[2, 0] - 0.04))
    starts, last = selection._insert_starts(problem, trimmed)
    assert last
    kept = track.t_s[trimmed.inliers][-1]
    first = starts[0][ParamLayout(3).times][-1]
    assert len(starts) == selection.INSERT_STARTS and kept < first < events[2, 0]
    bigger, sol2 = selection.add_missed_bounce(problem, trimmed)
    # within a sixth of a frame: four frames after it, the last bounce's own noise
    assert abs(sol2.params[bigger.full.times][-1] - events[2, 0]) < 0.005
    # An arc that ends on its inliers offers no such start.
    assert selection._insert_starts(problem, replace(sol, inliers=np.ones_like(sol.inliers)))[0] == []


def test_the_new_arc_a_fit_must_keep_is_on_the_inserted_bounces_side():
    # Frames trimmed at the track's end count against a bounce inserted last, not first.
    events, track, problem, sol = _two_of_three_bounces(3, 0.12)
    tail_cut = replace(sol, inliers=np.r_[np.ones(len(track.t_s) - 2, bool), False, False])
    assert not selection._keeps_the_new_arc(problem, tail_cut, last=True)
    assert selection._keeps_the_new_arc(problem, tail_cut, last=False)


def _ending_in_a_bad_frame(seed: int) -> tuple[np.ndarray, Track]:
    """A three-bounce throw seen for three frames after its last bounce, whose very last
    frame is no flight (12 px off the arc, its radius 6 px large: the throw ended during that
    frame's readout, phone seeds 25 and 28 of the rolling-shutter benchmark)."""
    rng = np.random.default_rng(seed)
    events, pos, t_end = drag_throw(rng, n_bounces=3, tail_s=0.10)
    track = observe(tilted_camera(), pos, t_end, rng)
    uv, r = track.uv_px.copy(), track.r_px.copy()
    uv[-1] += [9.0, 8.0]
    r[-1] += 6.0
    return events, replace(track, uv_px=uv, r_px=r)


def test_a_bad_last_frame_does_not_take_the_last_bounce_with_it(monkeypatch):
    # With the bad frame in, the arc after the last bounce cannot be fitted and all of its
    # frames were trimmed: the bounce was lost (5 of these 32 seeds), or fitted from the
    # frames before it alone (10 within 3 ms, up to 16.5 ms off). The fit solved again with
    # the trimmed end in but its last frame keeps them (24 within 3 ms, 1 lost).
    def last_bounce_errors() -> np.ndarray:
        out = []
        for seed in range(32):
            events, track = _ending_in_a_bad_frame(seed)
            fit = fit_throw(track, tilted_camera(), FitConfig())
            assert not fit.inliers[-1]  # the bad frame itself is never kept
            out.append(abs(fit.t_s[-1] - events[2, 0]) if len(fit.t_s) == 3 else np.inf)
        return np.array(out)

    taken_back = last_bounce_errors()
    assert np.sum(taken_back < 0.003) >= 21 and np.sum(np.isinf(taken_back)) <= 2, taken_back
    monkeypatch.setattr("annotate.robust._taking_back_the_tail", lambda problem, sol: sol)
    trimmed = last_bounce_errors()
    assert np.sum(trimmed < 0.003) <= 14 and np.sum(np.isinf(trimmed)) >= 3, trimmed


def test_the_tail_is_taken_back_only_as_a_run_that_continues_the_flight():
    # A fit that trimmed the track's last 7 frames: solved again with 6 of them in, a run of
    # good flight frames is taken back; with the first three of them off the arc (a ball
    # held where the arc later passes), those deeper ones are not taken back alone.
    from annotate.robust import _taking_back_the_tail

    rng = np.random.default_rng(5)
    cam, cfg = tilted_camera(), FitConfig()
    events, pos, t_end = drag_throw(rng, n_bounces=3, tail_s=0.3)
    track, _, _ = usable_frames(observe(cam, pos, t_end, rng))
    problem = FitProblem(track, cam, cfg, 3)
    sol = fit_robust(problem, initial_params(track, initial_bounces(track, cam, cfg), cam, cfg))
    n = len(track.t_s)
    assert sol.inliers[n - 8:].all()
    cut = replace(sol, inliers=np.r_[sol.inliers[:n - 7], np.zeros(7, bool)])
    back = _taking_back_the_tail(problem, cut)
    assert back is not cut and back.inliers[:n - 1].sum() == cut.inliers.sum() + 6

    uv = track.uv_px.copy()
    uv[n - 7:n - 4] += 20.0
    off = problem.on(replace(track, uv_px=uv))
    assert _taking_back_the_tail(off, cut) is cut
