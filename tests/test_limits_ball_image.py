"""The ball's diameter against its image in the footage (hitme.limits.check_ball_image)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hitme.errors import InputError
from hitme.limits import check_ball_image

F_PX, HEIGHT_M, D_M = 1150.0, 4.8, 0.17
R0_PX = F_PX * 0.5 * D_M / (HEIGHT_M - 0.5 * D_M)  # 20.7 px at the floor


def _ball_radii(n: int = 270, seed: int = 0) -> np.ndarray:
    """Radii of a ball bouncing under the camera: at the floor r0, up to 1.25 r0 higher."""
    rng = np.random.default_rng(seed)
    return R0_PX * (1.0 + 0.25 * rng.random(n)) + rng.normal(0.0, 0.3, n)


def test_a_stray_blob_of_the_balls_colour_is_no_image_of_it():
    """Measured on a CRF 30 session (hd seed 4): 43 of 315 detections were a 3 px smear of
    the ball's colour a skipped block kept in place for 1.4 s; the 10th percentile of all the
    radii was 1.6 px and the right diameter was refused."""
    radii = np.concatenate([_ball_radii(), np.full(43, 1.64)])
    assert check_ball_image(D_M, radii, F_PX, HEIGHT_M) == D_M


def test_a_wrong_diameter_is_still_refused_with_stray_blobs():
    radii = np.concatenate([_ball_radii(), np.full(43, 1.64)])
    with pytest.raises(InputError, match=r"0\.5 m ball images .* the ball in the footage is 4[12]\.\d px"):
        check_ball_image(0.5, radii, F_PX, HEIGHT_M)


@settings(max_examples=60, deadline=None)
@given(frac=st.floats(0.0, 0.4), stray=st.floats(0.5, 0.45 * R0_PX), seed=st.integers(0, 99))
def test_a_minority_of_stray_blobs_does_not_move_the_check(frac, stray, seed):
    """Stray detections of any size below half the ball's, up to 0.4 per detection of the ball
    (29 % of them all): the diameter the ball's own radii imply is accepted, one 1.9x off
    refused either way (the check allows 1.75x)."""
    ball = _ball_radii(seed=seed)
    radii = np.concatenate([ball, np.full(int(frac * len(ball)), stray)])
    assert check_ball_image(D_M, radii, F_PX, HEIGHT_M) == D_M
    for wrong in (D_M * 1.9, D_M / 1.9):
        with pytest.raises(InputError):
            check_ball_image(wrong, radii, F_PX, HEIGHT_M)


def test_tiny_and_few_radii_do_not_break_the_check():
    """Radii a float's rounding apart (the median's window then holds only the larger) and a
    single detection."""
    assert check_ball_image(D_M, [1e-20, R0_PX], F_PX, HEIGHT_M) == D_M
    assert check_ball_image(D_M, [1e-17, R0_PX], F_PX, HEIGHT_M) == D_M
    assert check_ball_image(D_M, [R0_PX], F_PX, HEIGHT_M) == D_M
    assert check_ball_image(D_M, [np.nan, 0.0, R0_PX], F_PX, HEIGHT_M) == D_M
