"""The obstacle memory (``ttclab.obstacle_memory``) on hand-worked frames: a trunk passed beside the path."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from ttclab.decision import FrameDecision
from ttclab.geometry import GeometryConfig
from ttclab.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from ttclab.obstacles import Obstacles

K = np.array([[200.0, 0, 128], [0, 200.0, 80], [0, 0, 1]])
SIZE = (256, 160)
GEO = GeometryConfig()
I3 = np.eye(3)


def _decision(ts_us: int, alarm: bool, front=None, ttc_s: float = np.inf, sigma: float = 0.1):
    """A frame decision of the obstacle rule with one obstacle (or none: ``front`` None)."""
    obs = None
    if front is not None:
        obs = Obstacles(
            label=np.zeros(0, np.int64), inv_ttc=np.array([1 / ttc_s]), ttc_s=np.array([ttc_s]),
            sigma=np.array([sigma]), p_alarm=np.array([float(alarm)]), n_tracks=np.array([5]),
            cpa=np.zeros((1, 3)), front_track=np.array([0]), best=0,
        )  # fmt: skip
    z3 = np.zeros((0, 3))
    return FrameDecision(
        ts_us=ts_us, track_ids=np.zeros(0, np.int64), status=np.zeros(0, np.int8), ttc_s=np.zeros(0),
        cpa=z3, velocity=z3, position=z3, min_ttc_s=ttc_s if front is not None else np.inf,
        chosen_track_id=-1, primitive=np.full(2, np.nan), alarm=alarm, p_alarm=float(alarm),
        obstacles=obs, front=front,
    )  # fmt: skip


def _remember_trunk(mem: ObstacleMemory) -> None:
    # a trunk 0.5 m to the left, 0.6 m ahead, the robot walking at 1 m/s: u = 200 · (−0.5 / 0.6) + 128 < 0,
    # out of view; its obstacle TTC 0.6 s (the point's own: 0.6 / 1)
    front = (np.array([-0.5, 0.0, 0.6]), np.array([0.0, 0.0, -1.0]))
    dec = _decision(0, True, front, ttc_s=0.6)
    assert mem.step(dec, I3, K, SIZE, GEO, 0.5) is dec and mem.active


def test_obstacle_out_of_view_keeps_the_alarm_for_max_age():
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True, max_age_s=0.12))
    _remember_trunk(mem)
    for k, ts in enumerate((40_000, 80_000, 120_000), start=1):
        out = mem.step(_decision(ts, False), I3, K, SIZE, GEO, 0.5)
        ttc = 0.6 - 0.04 * k  # constant velocity, no rotation: z = 0.6 − 0.04 k, TTC = z / 1 m/s
        assert out.alarm and out.remembered and out.chosen_track_id == -1
        assert out.min_ttc_s == pytest.approx(ttc, abs=1e-12)
        assert out.p_alarm == pytest.approx(float(ndtr((1 / ttc - 1.0) / 0.1)))
        assert np.allclose(out.primitive, [1.0, 0.0])  # away from the CPA (−0.5, 0, 0): to the right
    out = mem.step(_decision(160_000, False), I3, K, SIZE, GEO, 0.5)  # 0.16 s old: forgotten
    assert not out.alarm and not out.remembered and not mem.active


def test_own_alarm_wins_and_replaces_the_memory():
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
    _remember_trunk(mem)
    own = _decision(40_000, True, (np.array([0.2, 0.0, 0.5]), np.array([0.0, 0.0, -1.0])), ttc_s=0.5)
    assert mem.step(own, I3, K, SIZE, GEO, 0.5) is own
    assert np.allclose(mem.position, [0.2, 0.0, 0.5]) and mem.ttc_seen_s == 0.5


def test_forgotten_when_back_in_view_behind_without_rotation_or_estimate():
    cases = {
        # the camera turns 60° towards the trunk between the frames: it is in view again, at u ≈ 194
        "in view": (
            np.array([[np.cos(-np.pi / 3), 0, np.sin(-np.pi / 3)], [0, 1, 0],
                      [-np.sin(-np.pi / 3), 0, np.cos(-np.pi / 3)]]),  # fmt: skip
            _decision(40_000, False),
        ),
        "no rotation": (None, _decision(40_000, False)),
        "no estimate": (I3, _decision(40_000, False)),
    }
    cases["no estimate"][1].reason = "ego-motion-check"
    for name, (R_rel, dec) in cases.items():
        mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
        _remember_trunk(mem)
        out = mem.step(dec, R_rel, K, SIZE, GEO, 0.5)
        assert out is dec and not mem.active, name
    # an obstacle alarmed by its expansion while its front point itself was not closing: nothing to move on
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
    front = (np.array([-0.5, 0.0, 0.6]), np.array([0.0, 0.0, 0.1]))
    mem.step(_decision(0, True, front, ttc_s=0.6), I3, K, SIZE, GEO, 0.5)
    assert not mem.step(_decision(40_000, False), I3, K, SIZE, GEO, 0.5).alarm and not mem.active
    # passed: 0.7 s later the point is behind the camera (z < 0)
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True, max_age_s=1.0))
    _remember_trunk(mem)
    assert not mem.step(_decision(700_000, False), I3, K, SIZE, GEO, 0.5).alarm and not mem.active


def test_rotation_moves_the_point_into_the_current_axes():
    # the camera yaws by +5° (towards +x) between the frames: R_rel = the current axes in the previous
    # camera; the remembered point is expressed in the new axes, R_relᵀ (r + v Δt)
    a = np.deg2rad(5.0)
    R_rel = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
    _remember_trunk(mem)
    out = mem.step(_decision(40_000, False), R_rel, K, SIZE, GEO, 0.5)
    r_prev = np.array([-0.5, 0.0, 0.56])
    assert np.allclose(mem.position, R_rel.T @ r_prev)
    assert np.allclose(mem.velocity, R_rel.T @ np.array([0.0, 0.0, -1.0]))
    # the point's TTC z / (−v_z) in the new axes, scaled to the obstacle's 0.6 s when last seen
    r, v = R_rel.T @ r_prev, R_rel.T @ np.array([0.0, 0.0, -1.0])
    assert out.remembered and out.min_ttc_s == pytest.approx(0.6 * (r[2] / -v[2]) / 0.6)


def test_state_round_trip_and_config_errors():
    mem = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
    _remember_trunk(mem)
    other = ObstacleMemory(ObstacleMemoryConfig(enabled=True))
    other.load_state_dict(mem.state_dict())
    a = mem.step(_decision(40_000, False), I3, K, SIZE, GEO, 0.5)
    b = other.step(_decision(40_000, False), I3, K, SIZE, GEO, 0.5)
    assert a.min_ttc_s == b.min_ttc_s and a.p_alarm == b.p_alarm and np.array_equal(a.primitive, b.primitive)
    with pytest.raises(ValueError, match="scalars"):
        other.load_state_dict({"scalars": np.zeros(2), "position": np.zeros(3), "velocity": np.zeros(3)})
    with pytest.raises(ValueError, match="max_age_s"):
        ObstacleMemoryConfig(max_age_s=0.0)


def test_pipeline_checkpoint_carries_the_memory(tmp_path):
    from ttclab import pipeline
    from ttclab.config import PipelineConfig
    from ttclab.tracking import TrackManager

    conf = PipelineConfig.preset("default", **{"decision.memory.enabled": True})
    assert not PipelineConfig.preset("paper").decision.memory.enabled
    mem = ObstacleMemory(conf.decision.memory)
    _remember_trunk(mem)
    pipeline._save_state(tmp_path, pipeline._State(3, TrackManager(conf.tracking), [], memory=mem), "d")
    back = pipeline._load_state(tmp_path, conf, "d").memory
    assert back is not None and back.active and back.ts_us == mem.ts_us
    np.testing.assert_array_equal(back.position, mem.position)
    np.testing.assert_array_equal(back.velocity, mem.velocity)
    assert (back.ttc_seen_s, back.sigma) == (mem.ttc_seen_s, mem.sigma)
