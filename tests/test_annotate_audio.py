"""Impact-sound refinement of bounce times (annotate.audio)."""

from __future__ import annotations

import numpy as np

from annotate.audio import SPEED_OF_SOUND_MPS, AudioTrack, onset_near, refine_times


def _track(onsets, rate=48000, duration=4.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    x = 0.002 * rng.standard_normal(len(t))
    for t0 in onsets:
        tau = t - t0
        on = tau >= 0
        x[on] += 0.2 * np.exp(-tau[on] / 0.01) * np.sin(2 * np.pi * 430 * tau[on])
    return AudioTrack(x.astype(np.float32), rate, 0.0)


def test_onset_is_found_to_a_fraction_of_a_millisecond():
    onsets = [0.5123, 1.2071, 2.9002]
    tr = _track(onsets)
    for t0 in onsets:
        assert abs(onset_near(tr, t0 + 0.01) - t0) < 2e-4


def test_refinement_uses_sound_delay_and_offset():
    rng = np.random.default_rng(1)
    t_true = np.array([0.4, 0.9, 1.5, 2.2, 2.8, 3.3])
    contact = np.c_[rng.uniform(0, 4, (6, 2)), np.zeros(6)]
    cam = np.array([2.0, 0.9, 4.8])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    offset = 0.030  # the container's audio runs 30 ms late
    tr = _track(t_true + delay + offset)
    sigma_v = np.full(6, 0.002)
    t_video = t_true + rng.normal(0, 0.002, 6)
    ref = refine_times(tr, t_video, sigma_v, contact, cam)
    assert abs(ref.offset_s - offset) < 0.003
    assert np.sqrt(np.mean((ref.t_refined_s - t_true) ** 2)) < np.sqrt(np.mean((t_video - t_true) ** 2))
    synced = refine_times(tr, t_video, sigma_v, contact, cam, offset_s=offset)
    assert np.abs(synced.t_refined_s - t_true).max() < 5e-4


def test_too_few_sounds_is_none():
    tr = _track([])
    assert refine_times(tr, [1.0, 2.0, 3.0], [0.001] * 3, np.zeros((3, 3)), np.zeros(3)) is None


def test_refined_bounces_keep_a_positive_semidefinite_covariance():
    # Regression: with the audio offset estimated from one throw, a refined sigma can exceed
    # the video one; scaling the correlations by sigma_refined / sigma_video then pushed them
    # to +-1 and estimate refused the bounce (not positive semi-definite). Exact scaling is
    # w_v sigma_video / sigma_refined.
    from annotate.audio import refine_table

    rng = np.random.default_rng(4)
    t_true = np.array([0.6, 1.23, 1.8, 2.3])
    contact = np.c_[rng.uniform(0, 3, (4, 2)), np.zeros(4)]
    cam = np.array([1.5, 1.1, 4.2])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    tr = _track(t_true + delay + 0.001)
    sigma_v = np.array([0.0012, 0.0024, 0.0030, 0.0030])
    table = {"t_s": t_true + rng.normal(0, 1, 4) * sigma_v, "sigma_t_s": sigma_v,
             "x_m": contact[:, 0], "y_m": contact[:, 1], "throw": np.ones(4, int),
             "sigma_x_m": np.full(4, 0.0026), "sigma_y_m": np.full(4, 0.0026),
             "corr_tx": np.array([-0.6, -0.5, -0.4, 0.3]),
             "corr_ty": np.array([-0.75, -0.3, 0.2, -0.5]),
             "corr_xy": np.array([0.17, 0.15, 0.1, 0.0])}
    summary = refine_table(table, tr, cam, trust_sync=False, warnings=[])
    assert summary["used"]
    assert (table["sigma_t_s"] > table["sigma_t_video_s"]).any()  # the case of the bug
    for k in range(4):
        a, b, c = table["corr_tx"][k], table["corr_ty"][k], table["corr_xy"][k]
        corr = np.array([[1, a, b], [a, 1, c], [b, c, 1]])
        assert np.linalg.eigvalsh(corr).min() >= 0
        assert abs(a) <= abs([-0.6, -0.5, -0.4, 0.3][k])  # the mix never adds correlation


def test_a_shared_video_error_is_carried_through_the_estimated_offset():
    """An unknown readout moves every bounce's video time by its row's share of it; the
    audio-video offset is fitted to those times and passes their mean shift to every refined
    time, so the refined sigma must carry it (not average it out over the throws)."""
    rng = np.random.default_rng(7)
    t_true = np.array([0.4, 0.9, 1.5, 2.2, 2.8, 3.3])
    contact = np.c_[rng.uniform(0, 4, (6, 2)), np.zeros(6)]
    cam = np.array([2.0, 0.9, 4.8])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    tr = _track(t_true + delay + 0.005)
    row = np.array([0.55, 0.9, 0.7, 0.95, 0.6, 0.8])  # each bounce's image row / height
    sigma_r, sigma_ind = 0.008, 0.001
    common = (row * sigma_r)[:, None]
    sigma_v = np.sqrt(sigma_ind**2 + common[:, 0] ** 2)
    z_with, z_without = [], []
    for _ in range(60):
        t_video = t_true + row * rng.normal(0, sigma_r) + rng.normal(0, sigma_ind, 6)
        for out, c in ((z_with, common), (z_without, None)):
            ref = refine_times(tr, t_video, sigma_v, contact, cam, groups=[1, 2, 3, 4, 5, 6],
                               common_s=c)
            out.append((ref.t_refined_s - t_true) / ref.sigma_refined_s)
    within = np.mean(np.abs(np.concatenate(z_with)) < 2)
    assert 0.90 <= within <= 0.995
    assert np.mean(np.abs(np.concatenate(z_without)) < 2) < 0.7  # main's sigma: overconfident
    # No shared part: the same numbers as before.
    plain = refine_times(tr, t_true, np.full(6, 0.002), contact, cam)
    zero = refine_times(tr, t_true, np.full(6, 0.002), contact, cam, common_s=np.zeros((6, 1)))
    np.testing.assert_allclose(zero.sigma_refined_s, plain.sigma_refined_s, rtol=1e-12)
