"""A contact the fit cannot time is tested for being spurious, whatever its velocity change.

On the simulated action camera (seed 4) a run of biased detections drew a kink that the fit
turned into two short hops: a real-looking velocity change (> 1.5 m/s, so the merge test was
skipped) at a time it could not pin down (15 ms sigma against 0.3-1 ms for the real
bounces); merging its flights lowered chi^2. Here: a contact put at the apex of a clean
synthetic flight and partly solved has the same signature.
"""

from __future__ import annotations

import numpy as np
from annotate_synth import drag_throw, observe, tilted_camera

from annotate import selection as sel
from annotate.fit import FitProblem
from annotate.fitconfig import FitConfig
from annotate.layout import ParamLayout
from annotate.robust import Solution
from annotate.trajectory import trajectory, velocity_at


def _apex_contact():
    cfg = FitConfig(exposure_s=0.002, fit_drag=False, drag_per_m=0.02134)
    cam = tilted_camera()
    rng = np.random.default_rng(1)
    events, pos, t_end = drag_throw(rng)
    track = observe(cam, pos, t_end, rng, exposure=0.002, fps=60.0, sigma_px=0.25)
    fit = sel.fit_throw(track, cam, cfg)
    lay = ParamLayout(3)
    ev, vi, vo, kap, rho = lay.unpack(fit.params)
    ta = 0.5 * (ev[1, 0] + ev[2, 0])
    xa = trajectory(fit.params, lay, np.array([ta]), cfg)[0]
    four = FitProblem(track, cam, cfg, 4)
    p4 = four.full.pack(np.r_[ev[:2].ravel(), ta, xa[0], xa[1], ev[2:].ravel()], vi, vo, kap,
                        rho)
    p, res = four.solve(p4, "linear", 3)
    return four, Solution(p, res, np.ones(len(track.t_s), bool), fit.sigma_px,
                          fit.sigma_r_px), cfg


def test_an_untimed_contact_is_a_suspect():
    four, sol, cfg = _apex_contact()
    t = four.full.unpack(sol.params).events[:, 0]
    jump = np.linalg.norm(velocity_at(sol.params, four.full, t[2] + 1e-4, cfg)
                          - velocity_at(sol.params, four.full, t[2] - 1e-4, cfg))
    # Not a close pair, a velocity change that would have spared it the merge test ...
    assert np.diff(t).min() > sel.MIN_FLIGHT_S and jump > sel.SURE_BOUNCE_DV_MPS
    sig = sel._time_sigmas(four, sol)
    # ... but a time the fit cannot pin down, unlike the real bounces.
    assert sig[2] > 0.03 and np.all(np.delete(sig, 2) < 0.005)
    close, suspects = sel._suspects(four, sol)
    assert len(close) == 0 and suspects == {2}
    d = sel.prune_spurious_bounce(four, sol)[1]
    assert np.isfinite(d[2]) and np.all(np.isinf(np.delete(d, 2)))
