"""Obstacles in the simulator (real MuJoCo): contacts with ground truth, the region's
stiffness, fixed (clamping) vs free (transient), validation, no effect when untouched."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim import SimConfig, Simulator
from sim.obstacles import REGIONS, Mount, ObstaclePose, ObstacleSpec, RegionName
from sim.obstacles_overlap import ObstacleOverlapError
from sim.obstacles_pool import ObstacleCapacityError

# The wave's right wrist sweeps y from -0.26 to -0.45 m at z ≈ 1.45 m: a 10 cm sphere at
# y = -0.52 m is in its path (first touch about 2.09 s into the motion).
IN_PATH = (-0.02, -0.53, 1.49)
ARM = [f"r_arm_{n}" for n in ("sh_p1", "sh_r", "sh_p2", "el_y", "wr_r", "wr_y", "wr_p")]


def _wave_into(
    mount: Mount, region: RegionName = "hand", until: float = 3.0, hold_on_touch: bool = False
) -> Simulator:
    s = Simulator(SimConfig(seed=1, motion="wave"))
    s.run(1.6)  # the arm has risen past the obstacle's place
    s.add_obstacle(ObstacleSpec("sphere", (0.10,), IN_PATH, mount=mount, region=region))
    held = False
    while s.t < until:
        s.step()
        if hold_on_touch and not held and s.obstacle_contacts:
            s.hold(ARM)
            held = True
    return s


@pytest.fixture(scope="module")
def fixed_run():
    return _wave_into("fixed")


def test_obstacle_in_the_path_gives_a_contact_with_ground_truth(fixed_run):
    recs = fixed_run.obstacle_contacts
    assert recs and all(r.obstacle_id == 1 for r in recs)
    c = recs[0].to_dict()
    assert c["obstacle_id"] == 1 and c["link"].startswith("r_arm_")
    assert 1.9 < c["t_contact"] < 2.3
    assert c["peak_force"] > 20 and c["t_contact"] <= c["t_peak"]
    assert c["approach_speed"] > 0.05
    # the peak acted on the obstacle's surface: one radius (5 cm) from its centre
    assert np.linalg.norm(np.subtract(c["point"], IN_PATH)) == pytest.approx(0.05, abs=0.01)
    # impulse is the force integrated: at most peak × duration, at least a good share of it
    assert 0 < c["impulse"] <= c["peak_force"] * c["duration"] + 1e-9
    # energy stored in the region's spring at its largest compression: ½ k δ²
    assert c["energy"] == pytest.approx(0.5 * c["stiffness"] * c["max_compression"] ** 2)
    assert c["stiffness"] == REGIONS["hand"].stiffness and c["limit"] == 140.0
    assert c["verdict"] == ("within" if c["peak_force"] <= 140.0 else "exceeded")


def test_fixed_obstacle_gives_a_quasi_static_clamping_contact(fixed_run):
    c = fixed_run.obstacle_contacts[0].to_dict()
    assert c["kind"] == "quasi_static" and c["mount"] == "fixed"
    # the arm keeps pressing against the pinned obstacle: a long contact, not a bounce
    assert c["duration"] > 0.3
    o = fixed_run.obstacles[0]
    assert np.allclose(o["position"], IN_PATH, atol=1e-3)  # it did not move


def test_free_obstacle_gives_a_transient_contact_and_recoils():
    s = _wave_into("free", until=2.6)
    c = s.obstacle_contacts[0].to_dict()
    assert c["kind"] == "transient" and c["limit"] == REGIONS["hand"].transient_limit
    assert c["duration"] < 0.1
    moved = np.linalg.norm(np.subtract(s.obstacles[0]["position"], IN_PATH))
    assert moved > 0.02


@pytest.mark.parametrize("region", ["hand", "chest"])
def test_clamping_force_over_compression_is_the_region_stiffness(region: RegionName):
    """Quasi-static (the arm held pressing on a fixed obstacle): the contact force from
    mj_contactForce over the region's compression is the region's stiffness."""
    s = _wave_into("fixed", region=region, until=2.6, hold_on_touch=True)
    m, d = s.model, s.data
    skin = m.body("obstacle_0_skin").id
    f6 = np.zeros(6)
    force = np.zeros(3)  # world frame, on the obstacle
    for i in range(d.ncon):
        g1, g2 = d.contact.geom[i]
        if skin in (m.geom_bodyid[g1], m.geom_bodyid[g2]):
            mujoco.mj_contactForce(m, d, i, f6)
            f = d.contact.frame[i].reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
            force += f if m.geom_bodyid[g2] == skin else -f
    slides = [m.jnt_qposadr[m.joint(f"obstacle_0_s{a}").id] for a in "xyz"]
    delta = d.qpos[slides]
    assert np.linalg.norm(force) > 10 and np.linalg.norm(delta) > 1e-4
    assert np.linalg.norm(force) / np.linalg.norm(delta) == pytest.approx(
        REGIONS[region].stiffness, rel=0.1
    )


def test_holding_on_touch_lowers_the_peak_and_marks_the_reaction(fixed_run):
    held = _wave_into("fixed", hold_on_touch=True)
    a, b = fixed_run.obstacle_contacts[0], held.obstacle_contacts[0]
    assert b.t_contact == a.t_contact  # same seed, same motion: the same touch
    assert b.peak_force < a.peak_force
    assert b.t_reaction is not None and a.t_reaction is None
    assert b.t_reaction - b.t_contact <= s_cycle(held) + 1e-9
    assert b.t_stopped is not None and b.t_stopped >= b.t_reaction


def s_cycle(s: Simulator) -> float:
    return s.cfg.control_dt


def test_untouched_obstacle_changes_nothing():
    """A slot in use far from the robot leaves the simulation bit-identical."""
    runs = []
    for place in (False, True):
        s = Simulator(SimConfig(seed=4, motion="wave"))
        if place:
            oid = s.add_obstacle(ObstacleSpec("box", (0.2, 0.2, 0.2), (1.2, 1.2, 0.5)))
        qs = [s.step().tau for _ in range(150)]
        if place:
            s.move_obstacle(oid, ObstaclePose((1.0, -1.2, 0.4)))
            s.remove_obstacle(oid)
        qs += [s.step().tau for _ in range(50)]
        runs.append(np.array(qs))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_pool_is_bounded_and_ids_are_checked():
    s = Simulator(SimConfig(seed=0))
    ids = [
        s.add_obstacle(ObstacleSpec("sphere", (0.05,), (1.0, -1.4 + 0.3 * i, 0.2)))
        for i in range(8)
    ]
    with pytest.raises(ObstacleCapacityError, match="8 slots"):
        s.add_obstacle(ObstacleSpec("sphere", (0.05,), (1.0, 1.0, 1.0)))
    s.remove_obstacle(ids[3])
    assert s.add_obstacle(ObstacleSpec("sphere", (0.05,), (1.0, 1.0, 1.0))) == 9
    with pytest.raises(KeyError, match="id: no obstacle 4"):
        s.move_obstacle(4, ObstaclePose((0.0, 0.0, 1.0)))


def test_an_obstacle_inside_the_robot_is_refused_and_nothing_changes():
    """A 0.5 m sphere placed over the torso: the contact solver threw the arm past its
    joint limits for good. Refused instead, naming a link; ids are not used up."""
    s = Simulator(SimConfig(seed=0))
    for _ in range(20):
        s.step()
    q = s.true_state()[0]
    with pytest.raises(ObstacleOverlapError, match=r"position: the sphere would be \d+ mm inside"):
        s.add_obstacle(ObstacleSpec("sphere", (0.5,), (0.0, 0.0, 1.0)))
    assert s.obstacles == []
    for _ in range(20):
        s.step()
    assert np.abs(s.true_state()[0] - q).max() < 0.05  # nothing was thrown
    clear = s.add_obstacle(ObstacleSpec("sphere", (0.1,), (1.0, 0.0, 1.0)))
    assert clear == 1
    with pytest.raises(ObstacleOverlapError, match="inside"):
        s.move_obstacle(clear, ObstaclePose((0.0, 0.0, 1.0)))
    assert s.obstacles[0]["position"] == pytest.approx([1.0, 0.0, 1.0], abs=1e-6)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"region": "toe"}, "region"),
        ({"shape": "cone"}, "shape"),
        ({"mount": "glued"}, "mount"),
        ({"size": (0.0,)}, "size[0]"),
        ({"size": (5.0,)}, "size[0]"),
        ({"size": (0.1, 0.1)}, "size"),
        ({"shape": "capsule", "size": (0.2, 0.1)}, "size[1]"),
        ({"position": (math.nan, 0.0, 1.0)}, "position[0]"),
        ({"position": (0.0, 0.0, math.inf)}, "position[2]"),
        ({"position": (0.0, 9.0, 1.0)}, "position[1]"),
        ({"position": (0.0, 0.0)}, "position"),
        ({"quat": (0.0, 0.0, 0.0, 0.0)}, "quat"),
        ({"quat": (1.0, math.nan, 0.0, 0.0)}, "quat[1]"),
    ],
)
def test_bad_spec_names_the_field(kwargs, field):
    base = {"shape": "sphere", "size": (0.1,), "position": (0.0, -0.5, 1.4)}
    with pytest.raises(ValueError) as e:
        ObstacleSpec(**{**base, **kwargs})
    assert str(e.value).startswith(f"{field}:")


def test_spec_normalises_the_quaternion():
    spec = ObstacleSpec("box", (0.1, 0.2, 0.3), (0.0, 0.0, 1.0), quat=(2.0, 0.0, 0.0, 0.0))
    assert spec.quat == (1.0, 0.0, 0.0, 0.0)
