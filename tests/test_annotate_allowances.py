"""The throw-dependent size of the lit-side allowance (annotate.allowances.lit_allowance)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from annotate.allowances import UNKNOWN_SATURATED, lit_allowance, lit_pull
from annotate.fitconfig import FitConfig
from annotate.throws import MIN_MOTION_PX, Track

CFG = FitConfig()


def _track(move_px=(120.0, 0.0), lit=(1.0, 0.0), saturated=0.2, n=20) -> Track:
    """A throw moving by ``move_px`` from its first frame to its last, lit from ``lit``."""
    t = np.arange(n) / 30.0
    uv = np.array([400.0, 300.0]) + np.linspace(0.0, 1.0, n)[:, None] * np.asarray(move_px)
    sat = None if saturated is None else np.full(n, float(saturated))
    lit = np.asarray(lit, float) / np.hypot(*lit)
    return Track(t, uv, np.full(n, 11.0), np.arange(n), lit_uv=lit, saturated=sat)


def _expected(cos, share, cfg=CFG):
    b = cfg.lit_bias_px - cfg.trail_bias_px * cos + cfg.saturation_bias_px * share
    return float(np.hypot(b, cfg.lit_scatter_px))


def test_trailing_adds_to_the_pull_when_the_ball_is_lit_from_behind():
    """Lit on its leading side the codec's trailing takes back what the shading gives; lit
    on its trailing side the two add; across the motion only the shading and the clipping."""
    ahead = lit_allowance(_track(lit=(1.0, 0.0)), CFG)
    behind = lit_allowance(_track(lit=(-1.0, 0.0)), CFG)
    side = lit_allowance(_track(lit=(0.0, 1.0)), CFG)
    assert ahead == pytest.approx(_expected(1.0, 0.2))
    assert behind == pytest.approx(_expected(-1.0, 0.2))
    assert side == pytest.approx(_expected(0.0, 0.2))
    assert ahead < side < behind
    # The defaults under flicker or exposure steps: a ball lit straight ahead, 6 % of it at
    # the top, is near the scatter.
    assert lit_allowance(_track(saturated=0.06), CFG) == pytest.approx(
        np.hypot(0.15 - 0.14 + 0.85 * 0.06, 0.21))


def test_saturation_grows_the_allowance_and_unknown_is_taken_as_large():
    """The throw's mean saturated share (NaN rows left out); none measured: UNKNOWN_SATURATED."""
    assert lit_allowance(_track(saturated=0.6), CFG) > lit_allowance(_track(saturated=0.0), CFG)
    tr = _track(saturated=0.4)
    sat = tr.saturated.copy()
    sat[::2] = np.nan
    assert lit_allowance(replace(tr, saturated=sat), CFG) == pytest.approx(_expected(1.0, 0.4))
    for missing in (None, np.full(20, np.nan)):
        tr = replace(_track(), saturated=missing)
        assert lit_allowance(tr, CFG) == pytest.approx(_expected(1.0, UNKNOWN_SATURATED))


def test_a_throw_without_motion_or_lit_direction_takes_the_motion_as_across():
    still = _track(move_px=(0.5 * MIN_MOTION_PX, 0.0))
    assert lit_allowance(still, CFG) == pytest.approx(_expected(0.0, 0.2))
    unlit = replace(_track(), lit_uv=None)  # no shading either: no lit direction
    assert unlit.lit_direction() is None
    assert lit_allowance(unlit, CFG) == pytest.approx(_expected(0.0, 0.2))


def test_without_allowances_it_is_zero():
    assert lit_allowance(_track(lit=(-1.0, 0.0), saturated=0.9), CFG.without_allowances()) == 0.0


@given(angle=st.floats(-np.pi, np.pi), share=st.floats(0.0, 1.0),
       speed=st.floats(2 * MIN_MOTION_PX, 2000.0))
def test_allowance_is_the_rms_of_the_modelled_pull_and_the_scatter(angle, share, speed):
    """For any lit direction, motion and saturated share: sqrt(b^2 + s^2) with
    b = L - g cos(theta) + k f, never below the scatter s."""
    move = speed * np.array([np.cos(angle), np.sin(angle)])
    a = lit_allowance(_track(move_px=move, lit=(1.0, 0.0), saturated=share), CFG)
    assert a == pytest.approx(_expected(np.cos(angle), share), rel=1e-9)
    assert a >= CFG.lit_scatter_px - 1e-12


def test_steady_light_takes_the_smaller_scatter():
    """Under steady light at a fixed exposure what the three pulls leave is smaller
    (``steady_lit_scatter_px``: hd, its turned light and the near-overhead scenes, against
    the presets' flicker and exposure steps)."""
    steady = replace(CFG, steady_light=True)
    tr = _track(lit=(1.0, 0.0), saturated=0.06)
    b = CFG.lit_bias_px - CFG.trail_bias_px + CFG.saturation_bias_px * 0.06
    assert lit_allowance(tr, steady) == pytest.approx(np.hypot(b, CFG.steady_lit_scatter_px))
    assert lit_allowance(tr, steady) < lit_allowance(tr, CFG)
    assert CFG.steady_lit_scatter_px < CFG.lit_scatter_px


def test_lit_pull_on_the_benchmark_scenes():
    """The expected pull on hd's throws (lit direction 0.68 of the way along the motion, 6 %
    of the ball at the sensor's top): the trailing takes back most of the shading's pull;
    under the turned light (cos -0.94) it adds to it (docs/annotate.md, Error bars)."""
    assert lit_pull(CFG, 0.68, 0.06) == pytest.approx(0.106, abs=0.002)
    assert lit_pull(CFG, -0.94, 0.059) == pytest.approx(0.332, abs=0.002)
    np.testing.assert_allclose(lit_pull(CFG, np.array([1.0, -1.0]), np.array([0.0, 0.0])),
                               [CFG.lit_bias_px - CFG.trail_bias_px,
                                CFG.lit_bias_px + CFG.trail_bias_px])


def test_the_pipeline_fits_steady_footage_with_the_steady_scatter(monkeypatch):
    """annotate_bounces gives every fit FitConfig.steady_light from the footage's own
    brightness (Flicker.steady): the bundled sample (no flicker, no exposure step) is steady;
    the same footage read as flickering at 100 Hz is not."""
    from pathlib import Path

    import annotate.throwfits as tf
    from annotate.pipeline import AnnotateConfig, annotate_bounces

    sample = Path(__file__).resolve().parents[1] / "data" / "sample"
    if not (sample / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    seen = []
    real_fit, real_flicker = tf.fit_throws, tf.measure_flicker

    def fit_throws(tracks, rect, matched, cfg, *args):
        seen.append(cfg.steady_light)
        return real_fit(tracks, rect, matched, cfg, *args)

    monkeypatch.setattr(tf, "fit_throws", fit_throws)
    cfg = AnnotateConfig(video=sample / "overhead.mp4", grid=sample / "grid.json",
                         camera=sample / "overhead_camera.yaml")
    res = annotate_bounces(cfg)
    assert seen == [True] and res.summary["flicker"]["frequency_hz"] is None
    assert res.summary["flicker"]["steady"] is True
    monkeypatch.setattr(tf, "measure_flicker",
                        lambda *a: replace(real_flicker(*a), frequency_hz=100.0, depth=0.05))
    annotate_bounces(cfg)
    assert seen == [True, False]
