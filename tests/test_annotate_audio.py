"""Impact-sound refinement of bounce times (annotate.audio)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from annotate.audio import (
    SPEED_OF_SOUND_MPS,
    AudioTrack,
    median_loading,
    onset_near,
    refine_times,
)


def _track(onsets, rate=48000, duration=4.0, seed=0):
    # 4 s at 48 kHz by default; the many-session tests below use 16 kHz to stay fast.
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
    # Regression: with the audio offset estimated, a refined sigma can exceed the video one
    # (here: all bounces share a 3 ms error that the offset passes on whole, and the onsets
    # jitter by 1 ms); scaling the correlations by sigma_refined / sigma_video then pushed
    # them to +-1 and estimate refused the bounce (not positive semi-definite). The scaling
    # is w_v sigma_video / sigma_refined, never above 1.
    from annotate.audio import refine_table

    rng = np.random.default_rng(4)
    t_true = np.array([0.6, 1.23, 1.8, 2.3])
    contact = np.c_[rng.uniform(0, 3, (4, 2)), np.zeros(4)]
    cam = np.array([1.5, 1.1, 4.2])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    tr = _track(t_true + delay + 0.001 + rng.normal(0, 0.001, 4))
    common = np.full((4, 1), 0.003)
    sigma_v = np.sqrt(np.array([0.0002, 0.002, 0.002, 0.002]) ** 2 + 0.003**2)
    table = {"t_s": t_true + rng.normal(0, 1, 4) * sigma_v, "sigma_t_s": sigma_v,
             "x_m": contact[:, 0], "y_m": contact[:, 1], "throw": np.ones(4, int),
             "sigma_x_m": np.full(4, 0.0026), "sigma_y_m": np.full(4, 0.0026),
             "corr_tx": np.array([-0.6, -0.5, -0.4, 0.3]),
             "corr_ty": np.array([-0.75, -0.3, 0.2, -0.5]),
             "corr_xy": np.array([0.17, 0.15, 0.1, 0.0])}
    summary = refine_table(table, tr, cam, trust_sync=False, warnings=[], common_s=common)
    assert summary["used"]
    assert (table["sigma_t_s"] > table["sigma_t_video_s"]).any()  # the case of the bug
    # The estimated offset's share, which every refined time carries alike, is written out.
    shared = table["sigma_t_shared_s"]
    assert ((shared > 0) & (shared <= table["sigma_t_s"])).all()
    assert shared.max() <= summary["sigma_offset_s"] * (1 + 1e-12)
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
            ref = refine_times(tr, t_video, sigma_v, contact, cam,
                               common_s=c)
            out.append((ref.t_refined_s - t_true) / ref.sigma_refined_s)
    within = np.mean(np.abs(np.concatenate(z_with)) < 2)
    assert 0.90 <= within <= 0.995
    assert np.mean(np.abs(np.concatenate(z_without)) < 2) < 0.8  # unshared: overconfident
    # No shared part: the same numbers as before.
    plain = refine_times(tr, t_true, np.full(6, 0.002), contact, cam)
    zero = refine_times(tr, t_true, np.full(6, 0.002), contact, cam, common_s=np.zeros((6, 1)))
    np.testing.assert_allclose(zero.sigma_refined_s, plain.sigma_refined_s, rtol=1e-12)


def test_the_median_offset_takes_a_shared_shift_of_mixed_signs_as_its_middle_bounces_do():
    """A self-calibrated focal length one sigma long moves each throw's first bounce early and
    its later two late (``Rectification.lens_shift``). Where the shifts dominate the
    disagreements' own sigma, the median of the disagreements moves with the later bounces, by
    the full shift, where the column's mean is a third of it; where they are small, by their
    1/sigma-weighted mean. The refined times stay within 2 sigma 90-99 % of the time, where
    the column's mean as the loading leaves them overconfident."""
    a = 4e-3
    col = np.tile([-a, a, a], 3)
    np.testing.assert_allclose(median_loading(col[:, None], np.full(9, 1e-6)), [a], atol=1e-6)
    small, sig = 1e-9 * np.tile([-1.0, 1.0, 2.0], 3), np.linspace(1e-4, 9e-4, 9)
    np.testing.assert_allclose(median_loading(small[:, None], sig),
                               [np.sum(small / sig) / np.sum(1 / sig)], rtol=1e-3)
    np.testing.assert_allclose(median_loading(np.full((9, 1), 2e-4), sig), [2e-4], rtol=1e-12)
    rng = np.random.default_rng(3)
    t_true = 0.3 + 0.4 * np.arange(9)
    contact = np.c_[rng.uniform(0, 4, (9, 2)), np.zeros(9)]
    cam = np.array([2.0, 0.9, 4.8])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    tr = _track(t_true + delay + 0.005)
    sigma_ind = 5e-4
    sigma_v = np.hypot(sigma_ind, col)
    z, sig = [], []
    for _ in range(80):
        t_video = t_true + col * rng.normal() + rng.normal(0, sigma_ind, 9)
        ref = refine_times(tr, t_video, sigma_v, contact, cam, common_s=col[:, None])
        z.append((ref.t_refined_s - t_true) / ref.sigma_refined_s)
        sig.append(ref.sigma_refined_s)
    assert 0.90 <= np.mean(np.abs(np.concatenate(z)) < 2) <= 0.99
    assert np.median(sig) > 0.75 * a  # with the column's mean as the loading: about 0.5 a
    # Without noise, the unknown at +-1 sigma: each refined time is off by its loading, its
    # video weight w of its own shift and 1 - w of the median's, with the shift's sign.
    for u in (1.0, -1.0):
        ref = refine_times(tr, t_true + u * col, sigma_v, contact, cam, common_s=col[:, None])
        w = ref.video_weight
        loading = w * col + (1.0 - w) * a
        np.testing.assert_allclose(ref.t_refined_s - t_true, u * loading, atol=2e-5)
        # stated: the population median's shift, a little below a noiseless one's
        assert np.all(ref.sigma_refined_s >= 0.85 * np.abs(loading))


@given(st.integers(3, 15).flatmap(lambda n: st.tuples(
    st.lists(st.floats(-5e-3, 5e-3), min_size=n, max_size=n),
    st.lists(st.floats(1e-5, 5e-3), min_size=n, max_size=n))))
def test_the_median_loading_lies_within_the_shifts_and_flips_with_them(pair):
    col, sig = (np.array(v) for v in pair)
    got = median_loading(np.column_stack([col, -col, np.full(len(col), col[0])]), sig)
    assert col.min() - 1e-12 <= got[0] <= col.max() + 1e-12
    assert abs(got[1] + got[0]) <= 1e-9
    assert abs(got[2] - col[0]) <= 1e-12


def _trials(n, s_v, corr, audio_jitter_s, seed, **kw):
    """z-scores of refined times, offset errors and their sigmas over ``n`` simulated sessions
    of len(s_v) bounces whose video errors have sigmas ``s_v`` and correlation ``corr``."""
    rng = np.random.default_rng(seed)
    k = len(s_v)
    t_true = 0.3 + 0.55 * np.arange(k)
    contact = np.c_[rng.uniform(0, 4, (k, 2)), np.zeros(k)]
    cam = np.array([2.0, 0.9, 4.8])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    chol = np.linalg.cholesky(np.asarray(s_v)[:, None] * corr * np.asarray(s_v)[None, :])
    z, off_err, off_sig = [], [], []
    for i in range(n):
        onsets = t_true + delay + 0.02 + rng.normal(0, audio_jitter_s, k)
        tr = _track(onsets, rate=16000, duration=t_true[-1] + 0.5, seed=i)
        ref = refine_times(tr, t_true + chol @ rng.standard_normal(k), s_v, contact, cam, **kw)
        z.append((ref.t_refined_s - t_true) / ref.sigma_refined_s)
        off_err.append(ref.offset_s - 0.02)
        off_sig.append(ref.sigma_offset_s)
    return np.concatenate(z), np.array(off_err), np.array(off_sig)


def test_a_throws_shared_video_error_is_carried_through_the_offset():
    """Two throws of three bounces, each throw's video errors 80 % correlated (one fit): the
    estimated offset passes their mean on, and only the correlation says how much."""
    block = np.full((3, 3), 0.8) + 0.2 * np.eye(3)
    corr = np.kron(np.eye(2), block)
    s_v = np.full(6, 0.002)
    z, _, _ = _trials(80, s_v, corr, 1e-4, seed=3, correlation=corr)
    assert np.mean(np.abs(z) < 2) >= 0.95
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.05  # a median of 2.3 effective values: cautious
    z_ind, _, _ = _trials(80, s_v, corr, 1e-4, seed=3)  # told the bounces are independent
    assert np.mean(np.abs(z_ind) < 2) < 0.94
    assert np.sqrt(np.mean(z_ind**2)) > 1.3 * np.sqrt(np.mean(z**2))


def test_the_median_offset_states_its_own_error_with_unequal_video_sigmas():
    """Video sigmas of 0.5 and 5 ms: the median offset is far better than a mean of all six
    (1.7 ms), and the sigma it states is its error's: neither the mean video variance over
    the bounces (1.5 ms, over-cautious) nor the large-sample median formula (overconfident
    with six bounces, three of them broad)."""
    s_v = np.array([0.0005, 0.0005, 0.0005, 0.005, 0.005, 0.005])
    _, err, sig = _trials(80, s_v, np.eye(6), 1e-4, seed=5)
    assert np.sqrt(np.mean(err**2)) < 0.001
    assert np.median(sig) < 0.001
    assert 0.7 < np.sqrt(np.mean((err / sig) ** 2)) < 1.2


def test_the_onsets_own_scatter_is_measured():
    """Onsets 1 ms apart from the truth at random, video times 0.5 ms: sigma_audio is the 1 ms."""
    s_v = np.full(8, 0.0005)
    rng = np.random.default_rng(2)
    k = 8
    t_true = 0.3 + 0.45 * np.arange(k)
    contact = np.c_[rng.uniform(0, 4, (k, 2)), np.zeros(k)]
    cam = np.array([2.0, 0.9, 4.8])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    got = []
    for i in range(40):
        tr = _track(t_true + delay + rng.normal(0, 0.001, k), rate=16000, duration=4.0, seed=i)
        got.append(refine_times(tr, t_true + rng.normal(0, 0.0005, k), s_v, contact, cam,
                                offset_s=0.0).sigma_audio_s)
    assert 0.0008 < np.median(got) < 0.0012


def test_the_detections_common_delay_is_a_shared_column_carried_whole():
    """Every bounce's video time shares the detections' common delay
    (``FitConfig.common_lag_s``: the benchmark scenes' video times are 0.16 ms late on average):
    a column of :meth:`annotate.throwfits.Timed.shared_time_errors` beside the readout's and
    the drag's, which the estimated audio offset carries into every refined time whole, however
    many bounces it is estimated from."""
    from dataclasses import replace
    from types import SimpleNamespace

    from annotate.fitconfig import FitConfig
    from annotate.throwfits import Timed

    lag = FitConfig().common_lag_s
    assert abs(lag - 0.20e-3) < 1e-12
    per_throw = [SimpleNamespace(slope=np.array([[0.3, 0, 0], [0.6, 0, 0]])),
                 SimpleNamespace(slope=np.array([[0.9, 0, 0]]))]
    choice = SimpleNamespace(readout=SimpleNamespace(sigma_s=1e-3))
    timed = Timed(SimpleNamespace(lens_shift=None), [], {}, 0.0, choice, per_throw, None, None,
                  np.full(3, 5e-5), lag)
    np.testing.assert_allclose(timed.shared_time_errors(), [[3e-4, 5e-5, lag, 0.0],
                               [6e-4, 5e-5, lag, 0.0], [9e-4, 5e-5, lag, 0.0]])
    # Self-calibrated, the focal length's signed shift of each bounce is a fourth column.
    shifts = (np.array([[2e-4, 1e-3, 0.0], [-1e-4, 2e-3, 0.0]]), np.array([[3e-4, 0.0, 1e-3]]))
    timed = replace(timed, rect=SimpleNamespace(lens_shift=shifts))
    np.testing.assert_allclose(timed.shared_time_errors()[:, 3], [2e-4, -1e-4, 3e-4])
    # What the column relies on (refine_times' common_s, older than the column): refined
    # from 40 bounces of 0.6 ms video sigma, the common delay is not averaged down.
    t_true = np.arange(40) * 0.09 + 0.2
    contact = np.column_stack([np.full(40, 1.0), np.full(40, 2.0), np.zeros(40)])
    cam = np.array([1.5, 2.0, 4.0])
    delay = np.linalg.norm(contact - cam, axis=1) / SPEED_OF_SOUND_MPS
    tr = _track(t_true + delay)
    s_v = np.full(40, 0.6e-3)
    ref = refine_times(tr, t_true, s_v, contact, cam, common_s=np.full((40, 1), lag))
    plain = refine_times(tr, t_true, s_v, contact, cam)
    assert ref.sigma_refined_s.min() >= lag
    assert plain.sigma_refined_s.max() < 0.8 * lag
