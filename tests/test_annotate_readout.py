"""The rolling shutter in ``annotate``: row times, the readout's estimate and its sigma.

Oracles: synthetic tracks whose every observation is the ball's limb image at its row's
time (``t = PTS + R v / H``, v the image row, solved as a fixed point), computed independently
of the fit (``annotate_synth``: DOP853 flights, cv2.projectPoints limbs); synthetic row
profiles built from the flicker model directly; the Gaussian conditional by its textbook
formula.
"""

from __future__ import annotations

import numpy as np
import pytest
from annotate_synth import drag_throw, limb_image, tilted_camera

from annotate import readout as rs
from annotate.fitconfig import FitConfig
from annotate.flicker import COLUMN_STEP, RowProfiles, measure_flicker
from annotate.selection import fit_throw
from annotate.throws import Track

H = 1080


def observe_rolling(camera, pos, t_end, rng, readout_s, sigma_px=0.15, sigma_r=0.2,
                    exposure=0.004, fps=30.0, samples=3):
    """A track at frame times (PTS) whose ball is seen at its row's time."""
    t = np.arange(0.02, t_end, 1 / fps)
    off = np.linspace(-0.5, 0.5, samples) * exposure
    t_row = t.copy()
    for _ in range(4):  # the row depends on where the ball is when its row is exposed
        uv, _ = limb_image(camera, pos(t_row), 0.085)
        t_row = t + readout_s * uv[:, 1] / H
    X = pos((t_row[:, None] + off).ravel())
    uv, r = limb_image(camera, X, 0.085)
    uv = uv.reshape(len(t), -1, 2).mean(axis=1)
    r = r.reshape(len(t), -1).mean(axis=1)
    return Track(t, uv + rng.normal(0, sigma_px, uv.shape), r + rng.normal(0, sigma_r, r.shape),
                 np.arange(len(t)))


CFG = FitConfig(exposure_s=0.004, fit_drag=False, drag_per_m=0.02134)


def _throw(seed, readout_s):
    rng = np.random.default_rng(seed)
    cam = tilted_camera()
    events, pos, t_end = drag_throw(rng)
    return cam, events, observe_rolling(cam, pos, t_end, rng, readout_s)


def test_row_times_remove_the_rolling_shutter_bias():
    cam, events, track = _throw(3, 0.03)
    at_rows = fit_throw(track.shifted_rows(0.03, H), cam, CFG)
    at_pts = fit_throw(track, cam, CFG)
    err_rows = at_rows.t_s - events[:, 0]
    err_pts = at_pts.t_s - events[:, 0]
    assert np.all(np.abs(err_rows) < 3 * np.sqrt(at_rows.covariance[:, 0, 0]) + 1e-4)
    assert np.max(np.abs(err_rows)) < 1e-3
    # Ignoring the readout puts every bounce early by about readout x its row fraction.
    assert np.all(err_pts < -5e-3)


def test_throw_readout_slopes_predict_the_refit():
    cam, events, track = _throw(4, 0.03)
    fit = fit_throw(track.shifted_rows(0.015, H), cam, CFG)
    tr = rs.throw_readout(track.shifted_rows(0.015, H), fit, cam, CFG, H, 0.015)
    refit = fit_throw(track.shifted_rows(0.03, H), cam, CFG, start=fit)
    predicted = np.column_stack([fit.t_s, fit.xy_m]) + tr.slope * 0.015
    np.testing.assert_allclose(predicted[:, 0], refit.t_s, atol=2e-4)
    np.testing.assert_allclose(predicted[:, 1:], refit.xy_m, atol=3e-4)
    # The time slope is about the bounce's row fraction (what the audio regression uses).
    rows = cam.project(np.column_stack([events[:, 1:], np.full(len(events), 0.085)]))[:, 1] / H
    np.testing.assert_allclose(tr.slope[:, 0], rows, atol=0.15)


def test_ballistic_readout_sigma_is_honest():
    z = []
    for seed in range(10, 18):
        cam, _, track = _throw(seed, 0.028)
        fit = fit_throw(track.shifted_rows(0.0167, H), cam, CFG)
        tr = rs.throw_readout(track.shifted_rows(0.0167, H), fit, cam, CFG, H, 0.0167)
        z.append((tr.readout_s - 0.028) / tr.sigma_s)
    z = np.array(z)
    assert np.mean(np.abs(z) < 2) >= 0.75
    assert np.sqrt(np.mean(z**2)) < 1.6


def test_conditioning_is_the_gaussian_conditional():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 5))
    cov = a @ a.T + np.eye(5)
    theta = rng.normal(size=5)
    th, cv = rs.condition(theta, cov, 4, 0.7, 0.0)
    s12 = cov[:4, 4]
    np.testing.assert_allclose(th, theta[:4] + s12 / cov[4, 4] * (0.7 - theta[4]), atol=1e-12)
    np.testing.assert_allclose(cv, cov[:4, :4] - np.outer(s12, s12) / cov[4, 4], atol=1e-12)
    # With the readout itself uncertain its variance comes back through the slope.
    _, cv2 = rs.condition(theta, cov, 4, 0.7, 0.3)
    np.testing.assert_allclose(cv2 - cv, np.outer(s12, s12) / cov[4, 4] ** 2 * 0.09, atol=1e-12)


def test_audio_regression_recovers_the_slope_and_offset():
    rng = np.random.default_rng(2)
    slope = rng.uniform(0.1, 0.9, 15)
    y = 0.012 + 0.025 * slope + rng.normal(0, 3e-4, 15)
    r, s, off = rs.from_audio(y, slope, np.full(15, 3e-4))
    assert abs(r - 0.025) < 3 * s and s < 2e-3 and abs(off - 0.012) < 1e-3
    assert np.isnan(rs.from_audio(y[:2], slope[:2], np.full(2, 3e-4))[0])


def test_undetermined_readout_is_the_physical_range():
    out = rs.choose({"ballistic fit": (0.01, 0.5)}, 1 / 30)
    assert out.source.startswith("undetermined")
    # The middle, and half the width: a global shutter's 0 and a whole-frame readout's T
    # are 1 sigma away.
    assert out.readout_s == pytest.approx(1 / 60) and out.sigma_s == pytest.approx(1 / 60)
    # An estimate is used when it says more than a readout spread evenly over the range.
    assert rs.choose({"audio": (0.003, 0.009)}, 1 / 30).source == "audio"
    assert rs.choose({"audio": (0.003, 0.010)}, 1 / 30).source.startswith("undetermined")
    best = rs.choose({"ballistic fit": (0.02, 0.004), "flicker bands": (0.028, 1e-4)}, 1 / 30)
    assert (best.source, best.readout_s) == ("flicker bands", 0.028)


# --- flicker and exposure steps from row profiles --------------------------------------------


def _profiles(readout_s, f_hz, fps, n=150, h=540, depth=0.08, steps=((40, 1.2), (90, 0.85)),
              seed=0, jitter_s=5e-4):
    rng = np.random.default_rng(seed)
    scene = 120 + 60 * np.sin(np.arange(h) / 7.0) ** 2 + rng.normal(0, 5, h)
    t = np.arange(n) / fps + rng.normal(0, jitter_s, n)
    gain = np.ones(n)
    for k, ratio in steps:
        gain[k:] *= ratio
    phase = 0.4
    rows = np.arange(h)
    prof = np.array([scene * g * (1 + depth * np.cos(2 * np.pi * f_hz * (tk + readout_s * rows / h)
                                                      + phase)) for tk, g in zip(t, gain, strict=True)])
    return prof + rng.normal(0, 0.2, prof.shape), t


def test_bands_give_the_readout_and_the_mains_frequency():
    prof, t = _profiles(0.025, 100.0, 30.0)
    fl = measure_flicker(prof, t, 1080)  # profiles of a half-height thumbnail of 1080 rows
    assert fl.bands and fl.frequency_hz == 100.0
    assert abs(fl.readout_s - 0.025) < max(3 * fl.sigma_readout_s, 1e-4)
    assert fl.period_rows == pytest.approx(1080 / (100 * 0.025), rel=3e-3)
    assert fl.depth == pytest.approx(0.08, rel=0.1)
    assert [k for k, _ in fl.steps] == [40, 90]


def test_global_shutter_flicker_is_a_beat():
    prof, t = _profiles(0.0, 100.0, 30.0, steps=())
    fl = measure_flicker(prof, t, 540)
    assert not fl.bands and fl.frequency_hz == 100.0 and np.isnan(fl.readout_s)
    assert fl.steps == () and not fl.steady


def test_steady_light_is_neither_flicker_nor_an_exposure_step():
    """Flicker.steady (FitConfig.steady_light, the lit-side pull's smaller scatter): true only
    for footage whose brightness neither beats nor steps."""
    still, t = _profiles(0.0, 100.0, 30.0, depth=0.0, steps=())
    assert measure_flicker(still, t, 540).steady
    stepped, t = _profiles(0.0, 100.0, 30.0, depth=0.0, steps=((40, 1.26),))
    fl = measure_flicker(stepped, t, 540)
    assert fl.frequency_hz is None and [k for k, _ in fl.steps] == [40] and not fl.steady
    # Too short to look for flicker: not known to be steady.
    short = measure_flicker(still[:10], t[:10], 540)
    assert not short.measured and short.frequency_hz is None and not short.steady


@pytest.mark.parametrize("depth", [0.05, 0.10])
def test_exposure_steps_are_found_through_a_global_shutters_beat(depth):
    # 100 Hz at 30 fps beats the frames' level at 10 Hz by +-depth: frame-to-frame changes
    # of up to 2 depth, which hid 5 % steps (main: none of three found on the simulated
    # phone's global-shutter twin); with the beat divided out they stand out again.
    steps = ((30, 1.05), (75, 0.95), (120, 1.06))
    prof, t = _profiles(0.0, 100.0, 30.0, depth=depth, steps=steps, jitter_s=0.0)
    fl = measure_flicker(prof, t, 540)
    assert fl.frequency_hz == 100.0 and fl.depth == pytest.approx(depth, rel=0.15)
    assert [k for k, _ in fl.steps] == [30, 75, 120]
    np.testing.assert_allclose([r for _, r in fl.steps], [1.05, 0.95, 1.06], atol=0.01)


@pytest.mark.parametrize(("fps", "jitter_s"), [(60.0, 5e-4), (59.94, 0.0), (30.0, 1e-3)])
def test_bands_that_stand_still_give_the_readout(fps, jitter_s):
    # 120 Hz at 60 or 30 fps: the bands stand still, and a running mean removes them with
    # the scene (main: no readout). Their phase still varies over the video — frame-time
    # jitter, or 120 Hz drifting by 0.12 Hz against 59.94 fps — and that is their period.
    prof, t = _profiles(0.015, 120.0, fps, n=240, steps=((60, 1.2), (150, 0.85)),
                        jitter_s=jitter_s, seed=3)
    fl = measure_flicker(prof, t, 1080)
    assert fl.bands and fl.still and fl.frequency_hz == 120.0 and fl.aliases == ()
    assert abs(fl.readout_s / 0.015 - 1) < 0.01
    assert abs(fl.readout_s - 0.015) < 2 * fl.sigma_readout_s
    assert fl.sigma_readout_s < 0.05 * 0.015
    assert [k for k, _ in fl.steps] == [60, 150]


def test_frozen_bands_are_not_a_readout():
    # Exactly 60 fps under exactly 120 Hz, no jitter: the bands are part of the scene.
    prof, t = _profiles(0.015, 120.0, 60.0, steps=(), jitter_s=0.0)
    fl = measure_flicker(prof, t, 540)
    assert np.isnan(fl.readout_s) and fl.candidates() == []


def test_bands_are_measured_clear_of_clipped_pixels():
    # White paper that clips in the bright bands after a gain step: its rows' mean flattens
    # where it clips, by an amount that follows the lighting down the image: a biased period.
    rng = np.random.default_rng(5)
    h, w, n, fps, readout = 216, 64, 200, 60.0, 0.015
    rows = np.arange(h)[:, None]
    light = 1 + 0.3 * (rows / h) ** 2
    scene = np.where(np.arange(w)[None, :] < w // 2, 230.0, 110.0) * light / light.max()
    t = np.arange(n) / fps + rng.normal(0, 1e-3, n)
    gain = np.where(np.arange(n) >= 50, 1.26, 1.0)
    frames = [np.clip(g * scene * (1 + 0.09 * np.cos(2 * np.pi * 120 * (tk + readout * rows / h)))
                      + rng.normal(0, 1, (h, w)), 0, 255).astype(np.uint8)
              for tk, g in zip(t, gain, strict=True)]
    profiles = RowProfiles()
    for f in frames:
        profiles.add(np.repeat(f, COLUMN_STEP, axis=1))
    clear = measure_flicker(profiles.all(), t, h, profiles.unclipped())
    assert abs(clear.readout_s / readout - 1) < 0.005
    assert abs(clear.readout_s - readout) < 2 * clear.sigma_readout_s
    biased = measure_flicker(profiles.all(), t, h)
    assert abs(biased.readout_s / readout - 1) > 0.01


def test_aliases_of_still_bands_are_chosen_by_the_ballistic_fit():
    # At 20 fps both 100 and 120 Hz stand still: bands of P rows are 100 Hz at R or 120 Hz at
    # R * 100 / 120; the ballistic fit picks, and without it the mixture covers both.
    prof, t = _profiles(0.03, 120.0, 20.0, n=200, steps=(), jitter_s=1e-3, seed=2)
    fl = measure_flicker(prof, t, 1080)
    values = sorted(r for r, _ in fl.candidates())
    assert values == pytest.approx([0.03, 0.036], rel=0.01)
    per = [rs.ThrowReadout(0.025, 0.031, 0.001, np.zeros((3, 3)))]
    out = rs.footage_readout(per, fl.candidates(), None, 1 / 20)
    assert out.readout_s == pytest.approx(0.03, rel=0.01) and "ballistic" in out.source
    # 1.25 sigma from the other alias is no choice: the bands' tight sigma would then be
    # stated for what may be the wrong one.
    unsure = [rs.ThrowReadout(0.025, 0.031, 0.004, np.zeros((3, 3)))]
    out = rs.footage_readout(unsure, fl.candidates(), None, 1 / 20)
    assert "unresolved" in out.source and out.sigma_s >= 0.003
    vague = [rs.ThrowReadout(0.025, 0.031, 0.5, np.zeros((3, 3)))]
    mix = rs.footage_readout(vague, fl.candidates(), None, 1 / 20)
    assert mix.readout_s == pytest.approx(0.033, rel=0.01)
    assert mix.sigma_s >= 0.003 and "unresolved" in mix.source


def test_a_stated_readout_the_footage_contradicts_is_warned_with_both_values():
    stated = rs.given(0.015, "camera file")
    footage = rs.Readout(0.028, 0.001, "flicker bands")
    note = rs.readout_note(stated, footage)
    assert "15.00 ms" in note and "28.00 ± 1.00 ms" in note and "flicker bands" in note
    assert rs.readout_note(stated, rs.Readout(0.017, 0.001, "audio")) is None


def test_ballistic_readout_sigma_carries_the_unseen_centroid_bias():
    """A centroid bias the fit cannot see (here 0.3 px in v growing with the ball's height,
    one of annotate.fit's bias patterns) moves the ballistic readout as it moves the events:
    its sigma includes it. With the white-noise sigma alone 5 of these 8 throws were more than
    2 sigma off (down to -6 sigma); with the patterns none is."""
    import dataclasses

    # The allowance for a height-growing bias at the size of the one put in.
    allowed = dataclasses.replace(CFG, height_bias_px=0.3)
    white = CFG.without_allowances()
    z, z_white = [], []
    for seed in range(10, 18):
        cam, _, track = _throw(seed, 0.028)
        h = (track.r_px - track.r_px.min()) / np.ptp(track.r_px)
        uv = track.uv_px + np.column_stack([np.zeros(len(h)), 0.3 * (2 * h - 1)])
        biased = Track(track.t_s, uv, track.r_px, track.frame).shifted_rows(0.0167, H)
        fit = fit_throw(biased, cam, CFG)
        for cfg, out in ((allowed, z), (white, z_white)):
            tr = rs.throw_readout(biased, fit, cam, cfg, H, 0.0167)
            out.append((tr.readout_s - 0.028) / tr.sigma_s)
    assert np.all(np.abs(z) < 2), z
    assert np.sum(np.abs(z_white) > 2) >= 4, z_white


def test_a_readout_that_may_be_zero_suggests_stating_a_global_shutter():
    """0 within 3 sigma of the footage's own estimate (hd seed 2 without a camera file: 2.98
    +- 1.42 ms from the audio, its times +2.2 ms late on average): the hint names the estimate
    and the option; a rolling shutter the footage measures, or a stated readout, gets none."""
    note = rs.global_shutter_note(rs.Readout(0.0030, 0.0014, "audio"))
    assert "3.00 ± 1.40 ms (audio)" in note and "--readout 0" in note
    assert "by up to 3.00 ms" in note
    assert rs.global_shutter_note(rs.Readout(0.0, 0.0018, "audio")) is not None
    assert rs.global_shutter_note(rs.Readout(0.028, 0.00004, "flicker bands")) is None
    assert rs.global_shutter_note(rs.Readout(0.0046, 0.0015, "audio")) is None
    assert rs.global_shutter_note(rs.given(0.0, "--readout")) is None


def test_an_onset_of_another_sound_at_an_extreme_row_is_left_out():
    """hd benchmark seed 6 without its camera file: audio minus video (ms) of 15 bounces
    against their rows' slope; one onset (index 12) is 10 ms off the others at a low row,
    which pulls a least-squares line toward it. The robust line leaves it out, and the
    readout is that of the other onsets."""
    y = 1e-3 * np.array([-13.01, -14.44, -14.13, -21.85, -13.33, -12.01, -8.03, -11.11,
                         -12.61, -13.03, -15.09, -14.15, -3.42, -13.11, -12.79])
    slope = np.array([0.786, 0.862, 0.897, 0.743, 0.801, 0.82, 0.485, 0.639, 0.746, 0.777,
                      0.848, 0.886, 0.613, 0.735, 0.812])
    sig = 1e-3 * np.array([0.74, 0.6, 0.78, 4.12, 0.85, 1.22, 0.61, 0.68, 1.08, 0.72, 0.59,
                           0.82, 0.69, 0.65, 1.71])
    dr, s_dr = rs.audio_line(y, slope, sig)
    clean = np.ones(15, bool)
    clean[[3, 12]] = False
    ref = rs.from_audio(np.where(clean, y, np.nan), slope, sig)
    assert (dr, s_dr) == pytest.approx(ref[:2], rel=1e-12)
    # The least-squares line through all of them is pulled 4 ms/unit off, and three times
    # as unsure.
    pulled = rs.from_audio(y, slope, sig)
    assert abs(pulled[0] - dr) > 3e-3 and pulled[1] > 2 * s_dr
    assert np.isnan(rs.audio_line(y[:3], slope[:3], sig[:3])[0])
