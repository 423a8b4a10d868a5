"""The truth of ``estimate``: analytic flights, exact reproduction of a simulated experiment,
eq. 12 bounds, sampling rules, and the simulator's ``data/sample`` when it exists."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from estimate.flights import Flight
from estimate.truth import (
    BoundConfig,
    TruthConfig,
    assign_flights,
    estimate_truth,
    flight_bound,
    sample_truth,
)
from hitme.schemas import BOUNCES_COLUMNS, TRUTH_COLUMNS
from hitme.tables import load_bounces, load_truth, save_truth
from simulate import physics
from simulate import presets as sim_presets

G = 9.81
REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"


def simulate_drag_free(throws, diameter_m=0.17, restitution=0.7, slip=0.2, bounces=4,
                       fps=30.0, g=G):
    """An independent closed-form bouncing-ball experiment (no hitme code).

    Each throw is (t_release, release point of the centre, release velocity). The centre
    lands when z = D/2 (root of a quadratic); each bounce reverses v_z with restitution and
    removes a fraction of the horizontal speed. Returns the bounce table (floor contact
    points, zero sigmas) and the centre's trajectory at the frame times.
    """
    r = diameter_m / 2
    rows, segments = [], []
    for throw, (t, p, v) in enumerate(throws, start=1):
        p, v = np.array(p, float), np.array(v, float)
        for k in range(bounces + 1):
            # z(s) = p_z + v_z s - g s^2 / 2 = r  ->  s = (v_z + sqrt(v_z^2 + 2 g (p_z - r))) / g
            s = (v[2] + math.sqrt(v[2] ** 2 + 2 * g * (p[2] - r))) / g
            segments.append((throw, k, t, t + s, p.copy(), v.copy()))
            t = t + s
            p = p + v * s - 0.5 * g * s**2 * np.array([0, 0, 1.0])
            p[2] = r
            if k == bounces:
                break
            v = np.array([v[0] * (1 - slip), v[1] * (1 - slip), -restitution * (v[2] - g * s)])
            rows.append({"throw": throw, "bounce": k + 1, "t_s": t, "x_m": p[0], "y_m": p[1],
                         "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0,
                         "frame": int(round(t * fps)), "confidence": 1.0, "source": "auto"})
    bounces_df = pd.DataFrame(rows, columns=list(BOUNCES_COLUMNS))
    t_end = max(seg[3] for seg in segments)
    frames = np.arange(0.0, t_end, 1.0 / fps)
    traj = []
    for t in frames:
        for throw, k, t0, t1, p0, v0 in segments:
            if t0 <= t < t1:
                s = t - t0
                pos = p0 + v0 * s - 0.5 * g * s**2 * np.array([0, 0, 1.0])
                vel = v0 - g * s * np.array([0, 0, 1.0])
                traj.append({"t_s": t, "x_m": pos[0], "y_m": pos[1], "z_m": pos[2],
                             "vx_mps": vel[0], "vy_mps": vel[1], "vz_mps": vel[2],
                             "throw": throw, "segment": k})
    return bounces_df, pd.DataFrame(traj)


THROWS = [
    (0.2, [3.0, 2.5, 1.1], [-1.5, -1.2, 1.0]),
    (4.0, [0.5, 3.2, 1.3], [0.8, -1.9, 0.3]),
]


def test_exact_bounces_reproduce_the_simulated_trajectory_to_1e9_m():
    bounces, traj = simulate_drag_free(THROWS)
    truth = sample_truth(bounces, traj["t_s"], config=TruthConfig.for_ball(0.17))
    # Bounce-to-bounce segments only: the release flight and the tail after the last bounce
    # are not between two bounces and must not be invented.
    inner = traj[(traj["segment"] >= 1) & (traj["segment"] <= 3)]
    assert sorted(truth["sample"]) == sorted(inner.index)
    ref = traj.loc[truth["sample"]]
    for c in ("x_m", "y_m", "z_m"):
        assert np.abs(truth[c].to_numpy() - ref[c].to_numpy()).max() < 1e-9
    for c in ("vx_mps", "vy_mps", "vz_mps"):
        assert np.abs(truth[c].to_numpy() - ref[c].to_numpy()).max() < 1e-9
    assert (truth["throw"].to_numpy() == ref["throw"].to_numpy()).all()
    # Zero sigmas in, zero sigmas and a zero bound out.
    assert truth[[c for c in TRUTH_COLUMNS if c.startswith("sigma_")]].abs().max().max() == 0
    assert truth["delta_v_bound_mps"].max() == 0


def test_without_the_centre_height_term_the_truth_is_off_by_the_radius():
    bounces, traj = simulate_drag_free(THROWS)
    truth = sample_truth(bounces, traj["t_s"])
    ref = traj.loc[truth["sample"]]
    dz = ref["z_m"].to_numpy() - truth["z_m"].to_numpy()
    np.testing.assert_allclose(dz, 0.085, atol=1e-9)
    assert (truth["centre_height_m"] == 0).all()


def test_release_flight_is_reproduced_with_use_release():
    bounces, traj = simulate_drag_free(THROWS[:1])
    release = {"throw": 1, "bounce": 0, "t_s": THROWS[0][0], "x_m": THROWS[0][1][0],
               "y_m": THROWS[0][1][1], "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0,
               "frame": 6, "confidence": 1.0, "source": "manual", "event": "release",
               "z_m": THROWS[0][1][2]}
    table = pd.concat([pd.DataFrame([release]), bounces.assign(event="bounce")])
    # Default: the release row starts no flight (the paper's flights are bounce to bounce).
    default = sample_truth(table, traj["t_s"], config=TruthConfig.for_ball(0.17))
    assert not (traj.loc[default["sample"], "segment"] == 0).any()
    # With use_release the hand-to-first-bounce flight (a parabola from the release point at
    # its z_m to the first contact) is reproduced too.
    cfg = TruthConfig.for_ball(0.17, use_release=True)
    truth = sample_truth(table, traj["t_s"], config=cfg)
    ref = traj.loc[truth["sample"]]
    assert (ref["segment"] == 0).sum() > 10
    np.testing.assert_allclose(truth[["x_m", "y_m", "z_m"]].to_numpy(),
                               ref[["x_m", "y_m", "z_m"]].to_numpy(), atol=1e-9)


def test_analytic_flight_against_hand_computed_values():
    # x0 = (0, 0), x1 = (3, 4) in tau = 1.2 s: v_h = (2.5, 3.333..), v0_z = g tau / 2.
    table = pd.DataFrame({"throw": 7, "bounce": [3, 4], "t_s": [10.0, 11.2],
                          "x_m": [0.0, 3.0], "y_m": [0.0, 4.0], "sigma_t_s": 0.0,
                          "sigma_x_m": 0.0, "sigma_y_m": 0.0})
    t = np.array([10.0, 10.6, 11.2])
    truth = sample_truth(table, t)
    np.testing.assert_allclose(truth["vx_mps"], 2.5)
    np.testing.assert_allclose(truth["vy_mps"], 4.0 / 1.2)
    np.testing.assert_allclose(truth["vz_mps"], [G * 0.6, 0.0, -G * 0.6], atol=1e-12)
    np.testing.assert_allclose(truth["z_m"], [0.0, G * 1.2**2 / 8, 0.0], atol=1e-12)
    np.testing.assert_allclose(truth["x_m"], [0.0, 1.5, 3.0], atol=1e-12)
    assert (truth["throw"] == 7).all() and (truth["flight"] == 0).all()


def test_time_offset_shifts_the_clock_and_keeps_the_given_timestamps():
    table = pd.DataFrame({"throw": 1, "bounce": [1, 2], "t_s": [5.0, 6.0], "x_m": [0.0, 2.0],
                          "y_m": 0.0, "sigma_t_s": 0.001, "sigma_x_m": 0.0, "sigma_y_m": 0.0})
    truth = sample_truth(table, [0.4, 0.5, 2.0], time_offset_s=5.0)
    assert truth["t_s"].tolist() == [0.4, 0.5]
    np.testing.assert_allclose(truth["t_truth_s"], [5.4, 5.5])
    np.testing.assert_allclose(truth["x_m"], [0.8, 1.0])
    assert truth["sample"].tolist() == [0, 1]


def test_offset_sigma_adds_the_velocity_times_the_clock_sigma():
    table = pd.DataFrame({"throw": 1, "bounce": [1, 2], "t_s": [0.0, 1.0], "x_m": [0.0, 2.0],
                          "y_m": 0.0, "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0})
    truth = sample_truth(table, [0.25], time_offset_sigma_s=0.01)
    np.testing.assert_allclose(truth["sigma_x_m"], 2.0 * 0.01)
    np.testing.assert_allclose(truth["sigma_z_m"], abs(G * (0.5 - 0.25)) * 0.01)
    np.testing.assert_allclose(truth["sigma_vz_mps"], G * 0.01)
    np.testing.assert_allclose(truth["sigma_vx_mps"], 0.0, atol=1e-15)


def test_samples_outside_flights_between_throws_and_on_shared_bounces():
    table = pd.DataFrame({"throw": [1, 1, 1, 2, 2], "bounce": [1, 2, 3, 1, 2],
                          "t_s": [0.0, 1.0, 1.8, 3.0, 3.7], "x_m": [0, 2, 3.5, 1, 1.5],
                          "y_m": [0, 1, 1.5, 3, 2], "sigma_t_s": 0.0, "sigma_x_m": 0.0,
                          "sigma_y_m": 0.0})
    t = np.array([-1.0, 0.0, 1.0, 1.8, 2.5, 3.0, 3.7, 3.71])
    truth = sample_truth(table, t)
    assert truth["sample"].tolist() == [1, 2, 3, 5, 6]
    assert truth["flight"].tolist() == [0, 1, 1, 2, 2]
    # At a shared bounce the position is the bounce point whichever flight is used.
    np.testing.assert_allclose(truth[["x_m", "y_m", "z_m"]].iloc[1], [2, 1, 0], atol=1e-12)
    assert not truth.isna().any().any()
    assert list(truth.columns[:len(TRUTH_COLUMNS)]) == list(TRUTH_COLUMNS)
    assert {"flight", "delta_v_bound_mps"} <= set(truth.columns)


def test_rate_sampling_covers_each_flight_on_a_fixed_clock():
    table = pd.DataFrame({"throw": 1, "bounce": [1, 2], "t_s": [0.013, 0.5], "x_m": [0.0, 1.0],
                          "y_m": 0.0, "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0})
    result = estimate_truth(table, rate_hz=100)
    t = result.samples["t_s"].to_numpy()
    np.testing.assert_allclose(t, np.arange(2, 51) / 100)
    assert result.summary()["samples"] == 49


def test_paper_bound_on_the_paper_grid_matches_table_4_scale():
    # L = 4 m, n = 40 (Δx = 0.1 m), 30 fps: docs/paper-errata.md, erratum 2 gives 0.55 m/s for a 1 s
    # flight across the diagonal; hand computation of eq. 12's three terms.
    f = Flight(1, 1, 2, 0.0, 1.0, np.zeros(3), np.array([4.0, 4.0, 0.0]), np.zeros((6, 6)),
               (0, 1))
    b = flight_bound(f, BoundConfig(cell_m=0.1, dtau_s=1 / 30))
    assert b.eps_position_mps == pytest.approx(0.2)
    assert b.eps_vertical_mps == pytest.approx(G / 60)
    assert b.eps_horizontal_mps == pytest.approx(math.sqrt(32) / 30)
    assert b.bound_mps == pytest.approx(0.2 + G / 60 + math.sqrt(32) / 30)
    short = 1 - 1 / 30
    assert b.bound_strict_mps == pytest.approx(
        2 * math.sqrt(2) * 0.1 / short + G / 60 + math.sqrt(32) / 30 / short)


def test_bound_from_sigmas_uses_k_sigma_and_sigma_tau():
    cov = np.diag([0.003**2, 0.01**2, 0.02**2, 0.004**2, 0.015**2, 0.01**2])
    f = Flight(1, 1, 2, 0.0, 0.8, np.zeros(3), np.array([1.2, 0.0, 0.0]), cov, (0, 1))
    b = flight_bound(f, BoundConfig(k_sigma=2.0))
    assert b.dx_m == pytest.approx(0.04)
    assert b.dtau_s == pytest.approx(2 * 0.005)
    assert b.bound_mps == pytest.approx(2 * 0.04 / 0.8 + G / 2 * 0.01 + 1.2 / 0.64 * 0.01)


def test_csv_round_trip_keeps_1e9_m(tmp_path):
    bounces, traj = simulate_drag_free(THROWS[:1])
    truth = sample_truth(bounces, traj["t_s"], config=TruthConfig.for_ball(0.17))
    save_truth(tmp_path / "truth.csv", truth)
    back = load_truth(tmp_path / "truth.csv").table
    assert np.abs(back[list(TRUTH_COLUMNS)].to_numpy() - truth[list(TRUTH_COLUMNS)]
                  .to_numpy()).max() < 1e-12


def test_assign_flights_skips_gaps():
    fl = tuple(Flight(1, b, b + 1, t0, t1, np.zeros(3), np.array([1.0, 0, 0]),
                      np.zeros((6, 6)), (b, b + 1))
               for b, (t0, t1) in enumerate([(0.0, 1.0), (2.0, 3.0)]))
    assert assign_flights(fl, [0.5, 1.5, 2.0, 3.0, 3.5]).tolist() == [0, -1, 1, 1, -1]


def _scene_drag_constant(scene: dict) -> float | None:
    ball = scene.get("ball", {}) if isinstance(scene, dict) else {}
    cd = ball.get("drag_coefficient", 0.0)
    if not cd:
        return 0.0
    try:
        area = math.pi * ball["diameter_m"] ** 2 / 4
        return ball["air_density_kgpm3"] * cd * area / (2 * ball["mass_kg"])
    except KeyError:
        return None


@pytest.mark.skipif(not (SAMPLE / "truth_bounces.csv").is_file(),
                    reason=f"{SAMPLE}/truth_bounces.csv not there yet (the simulator writes it)")
def test_sample_experiment_truth_bounces_reproduce_truth_trajectory():
    scene = json.loads((SAMPLE / "scene.json").read_text())
    scene = scene.get("config", scene)
    diameter = scene["ball"]["diameter_m"]
    k = _scene_drag_constant(scene)
    if k is None:
        pytest.skip("scene.json has drag but not the ball's mass/density to compute k")
    bounces = load_bounces(SAMPLE / "truth_bounces.csv")
    traj = pd.read_csv(SAMPLE / "truth_trajectory.csv")
    tol = 1e-9  # with drag too: RK4 shooting vs the simulator's DOP853 agree to ~1e-11 m
    cfg = TruthConfig.for_ball(diameter, drag_per_m=k)
    for _, rows in traj.groupby("camera"):
        rows = rows.reset_index(drop=True)
        truth = sample_truth(bounces, rows["t_s"].to_numpy(), config=cfg)
        assert len(truth) > 0
        ref = rows.loc[truth["sample"]]
        err = np.abs(truth[["x_m", "y_m", "z_m"]].to_numpy()
                     - ref[["x_m", "y_m", "z_m"]].to_numpy()).max()
        assert err < tol, f"max position error {err:.3g} m"
        verr = np.abs(truth[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()
                      - ref[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()).max()
        assert verr < 10 * tol
        assert (truth["throw"].to_numpy() == ref["throw"].to_numpy()).all()


def test_noisy_bounces_keep_the_truth_within_its_sigma_at_the_promised_rate():
    """Calibration: bounces perturbed by exactly their stated σ give a truth whose errors are
    N(0, σ_propagated): ~68.3% within 1σ and ~95.4% within 2σ, per component."""
    exact, traj = simulate_drag_free(THROWS)
    rng = np.random.default_rng(21)
    sig = {"sigma_t_s": 0.003, "sigma_x_m": 0.004, "sigma_y_m": 0.006}
    within1, within2 = [], []
    for _ in range(60):
        noisy = exact.assign(**sig)
        noisy["t_s"] = exact["t_s"] + rng.normal(0, sig["sigma_t_s"], len(exact))
        noisy["x_m"] = exact["x_m"] + rng.normal(0, sig["sigma_x_m"], len(exact))
        noisy["y_m"] = exact["y_m"] + rng.normal(0, sig["sigma_y_m"], len(exact))
        truth = sample_truth(noisy, traj["t_s"], config=TruthConfig.for_ball(0.17))
        ref = traj.loc[truth["sample"]]
        # Frames near a bounce may fall in the neighbouring flight after perturbation; the
        # model is then evaluated beyond its flight, so score frames well inside flights.
        inside = ref["segment"].between(1, 3).to_numpy()
        for c in ("x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"):
            z = (truth[c].to_numpy() - ref[c].to_numpy()) / truth[f"sigma_{c}"].to_numpy()
            within1.append(np.abs(z[inside]) < 1)
            within2.append(np.abs(z[inside]) < 2)
    p1, p2 = np.concatenate(within1).mean(), np.concatenate(within2).mean()
    assert 0.64 < p1 < 0.72, p1
    assert 0.93 < p2 < 0.97, p2


# The same check on *annotated* bounces lives in tests/test_pipeline_sample.py.


# Position and velocity tolerance per preset: 'small' is drag-free (eq. 10 is exact, 1e-15
# measured); 'hd' has drag, which the truth models to first order in k (hitme.drag): measured
# 26 um and 0.28 mm/s against the simulator's DOP853, where the drag-free model is off by
# 2.0 mm and 32 mm/s (the RK4 shooting this replaced matched to 1e-9).
PRESET_TOLERANCE = {"small": (1e-9, 1e-8), "hd": (5e-5, 5e-4)}


@pytest.mark.parametrize("preset_name", ["small", "hd"])
def test_simulator_physics_is_reproduced_from_its_bounces(preset_name):
    """Cross-check against the simulator's own motion model (drag-free 'small', drag 'hd'),
    in memory, independent of data/sample."""
    cfg = sim_presets.preset(preset_name)
    motion = physics.simulate_motion(cfg)
    k = physics.drag_constant(cfg.ball)
    rows = [{"throw": b.throw, "bounce": b.bounce, "t_s": b.t_s, "x_m": b.contact_m[0],
             "y_m": b.contact_m[1], "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0}
            for b in motion.bounces()]
    t = np.arange(0.0, motion.duration_s, 1 / 30)
    p, v, which = motion.state(t)
    truth = sample_truth(pd.DataFrame(rows), t,
                         config=TruthConfig.for_ball(cfg.ball.diameter_m, drag_per_m=k))
    i = truth["sample"].to_numpy()
    assert len(i) > 0 and (truth["throw"].to_numpy() == which[i]).all()
    tol_x, tol_v = PRESET_TOLERANCE[preset_name]
    assert (k > 0) == (preset_name == "hd")
    assert np.abs(truth[["x_m", "y_m", "z_m"]].to_numpy() - p[i]).max() < tol_x
    assert np.abs(truth[["vx_mps", "vy_mps", "vz_mps"]].to_numpy() - v[i]).max() < tol_v


def test_a_time_error_all_bounces_share_moves_the_flight_not_its_duration():
    """Both bounce times 1 ms off by one shared error (annotate's estimated audio offset,
    column sigma_t_shared_s): mid-flight, vz = g ((t0 + t1) / 2 - t) is off by g x 1 ms and
    z by nothing; read as independent, vz would be off by g x 1 ms / sqrt(2) and z by the
    duration's error."""
    base = {"throw": 1, "bounce": [1, 2], "t_s": [0.0, 0.8], "x_m": [0.0, 1.0], "y_m": 0.0,
            "sigma_t_s": 0.001, "sigma_x_m": 1e-9, "sigma_y_m": 1e-9}
    shared = estimate_truth(pd.DataFrame(base | {"sigma_t_shared_s": 0.001}), [0.4]).samples
    alone = estimate_truth(pd.DataFrame(base), [0.4]).samples
    assert shared["sigma_vz_mps"].iloc[0] == pytest.approx(G * 0.001, rel=1e-3)
    assert alone["sigma_vz_mps"].iloc[0] == pytest.approx(G * 0.001 / math.sqrt(2), rel=1e-3)
    assert shared["sigma_z_m"].iloc[0] < 1e-6 < alone["sigma_z_m"].iloc[0]
    # The Monte Carlo over the parameters draws the shared error once for both bounces.
    table = pd.DataFrame(base | {"sigma_t_shared_s": 0.0006})
    mc = estimate_truth(table, rate_hz=50).check_monte_carlo(draws=4000).monte_carlo
    assert mc.median_rel_sigma_diff < 0.05
