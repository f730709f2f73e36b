"""The PyBullet layer: scenes, rendering, the gripper's contact physics, and the physical
validation of the annotations in small form (the chapter runs the full one)."""
import numpy as np
import pytest

from adapgrasp_lite.core import camera
from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.core import mechanics
from adapgrasp_lite.data.synth import annotate, scene
from adapgrasp_lite.core import catalogue
from adapgrasp_lite.data.synth import validate as V


def _cid(name):
    return catalogue.category(name)["id"]


@pytest.fixture(scope="module")
def cid():
    c = sim.connect()
    yield c
    sim.disconnect(c)


def test_render_instances_and_depth(cid):
    s = scene.sample_scene(np.random.default_rng(7))
    world = sim.build_scene(cid, s)
    rgb, depth, inst = sim.render(world, s["K"], s["cam_to_world"])
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert set(np.unique(inst)) == set(range(len(s["objects"]) + 1))  # every object visible, nothing else
    cam_h = s["cam_to_world"][2][3]
    assert np.median(depth[inst == 0]) == pytest.approx(cam_h, abs=2e-3)  # the table top at z = 0
    assert depth[inst > 0].min() < cam_h - 0.004  # objects stand above the table


def test_objects_rest_without_settling(cid):
    """Analytic placement: nothing moves when the world runs for a second."""
    s = scene.sample_scene(np.random.default_rng(3))
    world = sim.build_scene(cid, s)
    import pybullet as p

    before = [p.getBasePositionAndOrientation(b, physicsClientId=cid)[0] for b in world.bodies]
    for _ in range(240):
        p.stepSimulation(physicsClientId=cid)
    after = [p.getBasePositionAndOrientation(b, physicsClientId=cid)[0] for b in world.bodies]
    assert np.abs(np.subtract(before, after)).max() < 2e-3


def test_trial_arguments_checked():
    obj, gw = V.trial_setup(_cid("apple"), 0, 0)
    g = gw[0]
    with pytest.raises(ValueError, match="exactly one"):
        sim.run_grasp_trial(obj, 0, g[:3], g[3], g[4])
    with pytest.raises(ValueError, match="exactly one"):
        sim.run_grasp_trial(obj, 0, g[:3], g[3], g[4], final_width=g[5], force_threshold=5.0)
    with pytest.raises(IndexError):
        sim.run_grasp_trial(obj, 3, g[:3], g[3], g[4], final_width=g[5])
    with pytest.raises(ValueError, match="unknown gripper"):
        sim.run_grasp_trial(obj, 0, g[:3], g[3], g[4], final_width=g[5], gripper="suction")


def test_trial_is_deterministic(cid):
    a = V.run_condition(_cid("banana"), "fgw_high_gaw", 0, seed=1, cid=cid)
    b = V.run_condition(_cid("banana"), "fgw_high_gaw", 0, seed=1)  # a fresh client
    assert a == b


def test_widths_beyond_the_gripper_are_clipped_and_reported(cid):
    obj, gw = V.trial_setup(_cid("apple"), 0, 0)
    g = gw[0]
    r = sim.run_grasp_trial(obj, 0, g[:3], g[3], 0.5, final_width=g[5], cid=cid)
    assert r.clipped and r.final_width <= mechanics.GRIPPERS["compliant"].max_width


@pytest.mark.parametrize("name", ["cake", "egg", "rolling_pin"])
def test_contact_force_is_series_stiffness_times_depth(cid, name):
    """Hold force = k_c * (contact width - jaw width) / 2: the relation the FGW annotation uses."""
    obj, gw = V.trial_setup(_cid(name), 0, 0)
    go = annotate.object_grasps(obj, None)
    i = int(np.argmax(go[:, 7]))
    g = annotate.to_world(obj, go[i:i + 1])[0]
    tr = []
    r = sim.run_grasp_trial(obj, 0, g[:3], g[3], g[4], final_width=g[5], cid=cid, trace=tr)
    hold = [t for t in tr if t["phase"] == "hold"]
    depth_total = go[i, 4] - hold[-1]["width"]
    expect = mechanics.force_for_squeeze(depth_total, obj["profile"])
    assert np.mean(hold[-1]["force"]) == pytest.approx(expect, rel=0.1)
    assert r.outcome == "success"


def test_validation_fgw_at_high_gaw_lifts_intact():
    """The softest (cake), a fragile (egg), a soft heavy (eggplant) and rigid heavy ones (rolling pin, screwdriver)."""
    for name in ("cake", "egg", "eggplant", "rolling_pin", "screwdriver"):
        res = V.validate([_cid(name)], conditions=("fgw_high_gaw",), trials=3, seed=0)
        assert res["counts"][name]["fgw_high_gaw"]["success"] == 3, name


def test_validation_fixed_high_force_damages_soft_and_fragile_only():
    res = V.validate([_cid(n) for n in ("cake", "strawberry", "egg", "rolling_pin")], conditions=("fixed_force",),
                     trials=2, seed=0)
    for name in ("cake", "strawberry", "egg"):
        assert res["counts"][name]["fixed_force"]["damaged"] == 2, name
    assert res["counts"]["rolling_pin"]["fixed_force"]["damaged"] == 0


def test_validation_closing_beyond_fgw_and_rigid_fingers_damage_soft():
    res = V.validate([_cid("cake"), _cid("banana")], conditions=("beyond_fgw", "rigid_fgw"), trials=2, seed=0)
    for name in ("cake", "banana"):
        assert res["counts"][name]["beyond_fgw"]["damaged"] == 2
        assert res["counts"][name]["rigid_fgw"]["damaged"] == 2


def test_validation_low_gaw_turns_or_slips_more_than_high_gaw():
    names = ("screwdriver", "rolling_pin", "banana", "toothpaste")
    res = V.validate([_cid(n) for n in names], conditions=("fgw_high_gaw", "fgw_low_gaw"), trials=2, seed=0)
    hi = sum(res["counts"][n]["fgw_high_gaw"]["unstable"] for n in names)
    lo = sum(res["counts"][n]["fgw_low_gaw"]["unstable"] for n in names)
    assert lo >= hi + 4
