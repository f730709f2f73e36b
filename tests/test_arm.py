"""The Panda arm demo (arm.py): IK reaches, the finger axis follows yaw, the demo clears a table."""
import numpy as np
import pybullet as p
import pytest

from adapgrasp_lite.experiments import arm, adapgrasp_sim as experiments
from adapgrasp_lite.experiments import adapgrasp_trials
from adapgrasp_lite.core import camera
from adapgrasp_lite.sim import physics as sim


@pytest.fixture
def world():
    cid = sim.connect()
    yield cid
    sim.disconnect(cid)


def _box(cid, half, pos):
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    b = p.createMultiBody(0.1, col, -1, pos, physicsClientId=cid)
    p.changeDynamics(b, -1, lateralFriction=1.0, physicsClientId=cid)
    return b


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_ik_reaches_and_fingers_close_along_yaw(world, yaw):
    panda = arm.Panda(world, base_position=(-0.5, 0.0, 0.0))
    # a 4 cm x 10 cm box: the jaws must end 4 cm apart when the finger axis is along its short side
    half = [0.02, 0.05, 0.03] if yaw == 0.0 else [0.05, 0.02, 0.03]
    box = _box(world, half, [0.0, 0.0, 0.03])
    assert panda.move_to([0.0, 0.0, 0.2], yaw, steps=480) < 0.01
    panda.set_width(arm.MAX_WIDTH)
    panda.step(60)
    assert panda.move_to([0.0, 0.0, 0.03], yaw, steps=480) < 0.01
    panda.set_width(0.0)
    panda.step(120)
    assert panda.finger_width() == pytest.approx(0.04, abs=0.004)
    panda.move_linear([0.0, 0.0, 0.25], yaw)
    assert p.getBasePositionAndOrientation(box, physicsClientId=world)[0][2] > 0.15   # lifted with the hand


def test_demo_scene_objects_in_view_and_apart():
    sc = arm.demo_scene(seed=3, objects=4)
    K, T = np.asarray(sc["K"]), np.asarray(sc["cam_to_world"])
    assert len(sc["objects"]) == 4
    pos = np.array([o["position"] for o in sc["objects"]])
    uv = camera.world_to_pixel(pos, K, T)
    assert (uv[:, 0] > 0).all() and (uv[:, 0] < 640).all() and (uv[:, 1] > 0).all() and (uv[:, 1] < 480).all()
    d = np.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1) + np.eye(4)
    assert d.min() > 0.03


def test_demo_runs_to_an_empty_table_with_frames():
    r = arm.run_demo(adapgrasp_trials.ORACLE, seed=0, objects=2)
    assert r.cleared and r.remaining == 0 and r.stop_reason == "table empty"
    assert sum(g["success"] for g in r.grasps) == 2
    assert len(r.frames) >= 2 + 3 * len(r.grasps) and r.frames[0].image.shape == (240, 320, 3)
    assert all(a.t < b.t for a, b in zip(r.frames, r.frames[1:]))   # simulated time moves on
    fig = arm.frame_strip(r.frames)
    assert len(fig.axes) == len(arm.distinct_frames(r.frames)) <= len(r.frames)


def _frame(value, caption, t, shape=(24, 32, 3)):
    return arm.DemoFrame(np.full(shape, value, np.uint8), caption, t)


def test_the_strip_drops_frames_that_repeat_the_one_before():
    """A frame within plotting.SAME_IMAGE (mean |difference|) of the last kept one is dropped: 32 levels
    in one pixel of 768 (mean 0.04) is no new frame, 2 levels everywhere is; the last frame (the
    end) always stays; the titles carry the time."""
    import matplotlib

    matplotlib.use("Agg")
    near = _frame(10, "pre-grasp again", 1.0)
    near.image[0, 0] = 42   # 32 levels in 1 of 768 pixels: mean 0.04
    frames = [_frame(10, "start", 0.0), near, _frame(12, "closed", 2.0), _frame(12, "lifted", 3.0),
              _frame(12, "end: table empty", 4.0)]
    kept = arm.distinct_frames(frames)
    assert [f.caption for f in kept] == ["start", "closed", "end: table empty"]
    assert [f.caption for f in arm.distinct_frames(frames, threshold=0.01)] == [
        "start", "pre-grasp again", "closed", "end: table empty"]
    assert arm.distinct_frames([]) == []
    fig = arm.frame_strip(frames)
    assert [a.get_title() for a in fig.axes if a.get_title()] == [
        "t = 0.0 s: start", "t = 2.0 s: closed", "t = 4.0 s: end: table empty"]
