"""The camera's acceleration over the window: analytic trajectories, a hand-worked significance gate, and
the decision and expansion of an accelerating camera against their instantaneous truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.decision import DecisionConfig, ttc_for_window, window_acceleration
from ttclab.ego_acceleration import (
    ego_acceleration,
    expansion_correction,
    remove_acceleration,
    slope_of_t_squared,
)
from ttclab.expansion import optical_expansion
from ttclab.obstacles import ego_velocity
from ttclab.tracking import TrackWindow

H = 0.04
T_S = np.arange(-4, 1) * H  # 5 frames at 25 Hz, the last is now
K = np.array([[300.0, 0, 160], [0, 300.0, 100], [0, 0, 1]])


def test_quadratic_centres_give_half_the_acceleration_in_current_axes():
    R_now = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    v0, a = np.array([0.2, 0.0, 0.9]), np.array([0.0, 0.0, 1.5])  # camera axes: forward, speeding up
    c0 = np.array([5.0, -1.0, 2.0])
    centres = c0 + np.outer(T_S, R_now @ v0) + 0.5 * np.outer(T_S**2, R_now @ a)  # world axes
    q, se = ego_acceleration(T_S, centres, R_now, k=3.0)
    np.testing.assert_allclose(q, a / 2, atol=1e-9)  # convention pin: speeding up forward -> q_z > 0
    # with q removed, the line through the centres has the velocity now (t = 0), not the window mean
    v, _ = ego_velocity(T_S, centres, R_now, (q, se))
    np.testing.assert_allclose(v, -v0, atol=1e-9)
    v_line, _ = ego_velocity(T_S, centres, R_now)
    np.testing.assert_allclose(v_line, -(v0 + a * T_S.mean()), atol=1e-9)  # the middle of the window


def test_the_gate_keeps_only_a_significant_quadratic_term():
    """Hand-worked: a 4th-order pattern ε·(1, −4, 6, −4, 1) is orthogonal to 1, t, t² on five equally
    spaced times, so it leaves c₂ untouched and is all residual: RSS = 70 ε², SE(c₂) = √(70 ε²/2 · 1/14) / h²
    = √2.5 · ε / h² (the 1/14 is (AᵀA)⁻¹ of the quadratic in units of h)."""
    eps, delta = 1e-3, 2.0
    se_hand = np.sqrt(2.5) * eps / H**2  # 0.988 m/s²
    centres = np.zeros((5, 3))
    centres[:, 2] = 0.8 * T_S + eps * np.array([1, -4, 6, -4, 1]) + delta * T_S**2
    q, se = ego_acceleration(T_S, centres, np.eye(3), k=2.0)  # z = 2 / 0.988 = 2.02 > 2: kept
    np.testing.assert_allclose([q[2], se[2]], [delta, se_hand], rtol=1e-9)
    q, se = ego_acceleration(T_S, centres, np.eye(3), k=2.1)  # 2.02 < 2.1: the line is kept
    assert q[2] == 0.0 and se[2] == 0.0
    # the pattern alone: no quadratic term (round-off only), so none is kept
    centres[:, 2] -= delta * T_S**2
    assert not ego_acceleration(T_S, centres, np.eye(3), k=1.0)[0].any()
    # fewer than 4 frames: nothing to judge a quadratic by
    assert not ego_acceleration(T_S[-3:], centres[-3:], np.eye(3), k=0.0)[0].any()


def test_slope_of_t_squared_and_remove_acceleration():
    mask = np.array([[1, 1, 1, 1, 1], [0, 0, 1, 1, 1], [0, 0, 0, 0, 1]], bool)
    lever = slope_of_t_squared(T_S, mask)
    # all five frames: Σ(t − t̄)t² / Σ(t − t̄)² = −40 h³ / 10 h² = −4h; the last three: −4h³ / 2h² = −2h
    np.testing.assert_allclose(lever, [-4 * H, -2 * H, 0.0], atol=1e-12)
    r = np.zeros((1, 5, 3))
    np.testing.assert_allclose(remove_acceleration(r, T_S, [0.0, 0.0, 0.5])[0, :, 2], 0.5 * T_S**2)


def _accelerating_window(v0=0.6, a=1.5, obstacle_z=2.0):
    """A camera speeding up straight ahead at a point obstacle, with far static points to the sides."""
    c = np.stack([np.zeros(5), np.zeros(5), v0 * T_S + 0.5 * a * T_S**2], axis=1)  # c(0) = 0
    rng = np.random.default_rng(0)
    side = np.where(rng.random(40) < 0.5, -1.0, 1.0)
    bg = np.stack([side * rng.uniform(6, 10, 40), rng.uniform(-2, 2, 40), rng.uniform(5, 15, 40)], axis=1)
    pts = np.vstack([[[0.05, 0.0, obstacle_z]], bg])
    q = pts[:, None, :] - c[None]  # identity rotations: camera axes = world axes
    ts_us = np.round((T_S - T_S[0]) * 1e6).astype(np.int64)
    return TrackWindow(ts_us=ts_us, track_ids=np.arange(len(pts), dtype=np.int64),
                       uv=np.full((len(pts), 5, 2), np.nan), depth_m=q[..., 2].copy(), points_cam=q,
                       mask=np.ones((len(pts), 5), bool))  # fmt: skip


@pytest.mark.parametrize("lifting", ["per-observation", "static-landmark"])
def test_decision_of_an_accelerating_camera_uses_the_speed_now(lifting):
    from ttclab.config import PipelineConfig
    from ttclab.sba import solve_window

    v0, a, z = 0.6, 1.5, 2.0
    win = _accelerating_window(v0, a, z)
    sba = solve_window(win.points_cam, win.mask, PipelineConfig.preset("default").sba)
    assert sba.ok
    base = DecisionConfig(lifting=lifting)
    line = ttc_for_window(win, base, sba)
    now = ttc_for_window(win, DecisionConfig(lifting=lifting, ego_acceleration_k=3.0), sba)
    assert window_acceleration(win, sba, base) is None  # off by default (the paper's line)
    np.testing.assert_allclose(line.velocity[0, 2], -(v0 + a * T_S.mean()), atol=1e-6)  # 0.48 m/s
    np.testing.assert_allclose(now.velocity[0, 2], -v0, atol=1e-6)
    np.testing.assert_allclose(now.ttc_s[0], z / v0, rtol=1e-6)  # 3.33 s, not the line's 4.17 s
    assert line.ttc_s[0] == pytest.approx(z / (v0 + a * T_S.mean()), rel=1e-6)
    # the line's residuals held the acceleration (SE 0.02 m/s); with it removed, nothing is left
    assert line.velocity_se[0, 2] > 0.01 and now.velocity_se[0, 2] < 1e-6


def test_expansion_correction_recovers_the_inverse_ttc_now():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.8, 0.8, 120), rng.uniform(-0.5, 0.5, 120), np.full(120, 2.0)])
    v0, a = 0.6, 1.5  # speeding up: η now = 0.6 / 2 = 0.3, the window's line sees less
    cam_z = v0 * T_S + 0.5 * a * T_S**2
    uv = np.stack([(pts[:, :2] / (pts[:, 2:3] - z)) * K[0, 0] + K[:2, 2] for z in cam_z], axis=1)
    z_now = pts[:, 2] - cam_z[-1]
    res = optical_expansion(uv, T_S, z_now, K, None, 320)
    ok = np.isfinite(res.inv_ttc)
    assert ok.mean() > 0.8
    lag = (a / 2 / 2.0) * np.sum((-T_S) ** 3) / np.sum(T_S**2)  # (q_z / Z) Σx³/Σx², worked by hand
    np.testing.assert_allclose(res.inv_ttc[ok], 0.3 - lag, atol=1e-6)
    d_eta, d_se = expansion_correction(T_S, np.ones((120, 5), bool), z_now, a / 2, 0.1)
    np.testing.assert_allclose((res.inv_ttc + d_eta)[ok], 0.3, atol=1e-6)
    np.testing.assert_allclose(d_se, 0.1 / 2.0 * np.sum((-T_S) ** 3) / np.sum(T_S**2))
    # no depth or no earlier sample: no correction
    d_eta, _ = expansion_correction(T_S, np.eye(5, dtype=bool)[[4, 0]], np.array([2.0, np.nan]), 0.75, 0.1)
    np.testing.assert_array_equal(d_eta, [0.0, 0.0])


def test_config_rejects_a_negative_threshold():
    with pytest.raises(ValueError, match="ego_acceleration_k"):
        DecisionConfig(ego_acceleration_k=-1.0)
