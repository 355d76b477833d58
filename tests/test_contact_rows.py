"""The one-pass contact queries of the lift's retreat watch give what the separate queries give.

``Contacts.bodies_within_both`` / ``links_within_both`` against ``bodies_within`` /
``links_within``, and each gripper body's ``pads_and_parts`` against its ``pad_bodies`` and
``link_contacts`` (the box gripper: pads are links 0/1, the palm -1; a hand from its
description: pad links mapped to 0/1, every other link ``NON_PAD_PART``), on seeded rows in
pybullet's layout with distances around both thresholds."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from homegrasp.stages.sim.gripper_sim import GripperBody, RobotGripperBody
from homegrasp.stages.sim.physics import Contacts

TOUCH, DEEP = 0.002, -0.001


def _rows(rng: np.random.Generator, n: int) -> list[tuple]:
    """Rows as getContactPoints returns them: flag, bodyA, bodyB, linkA, linkB, posA, posB,
    normalB, distance, normalForce (the rest left out)."""
    out = []
    for _ in range(n):
        d = float(rng.choice([-0.003, DEEP, -0.0005, 0.0, 0.001, TOUCH, 0.004])) + float(rng.normal(0, 1e-4)) * rng.integers(2)
        out.append((0, 7, int(rng.integers(0, 6)), int(rng.integers(-1, 6)), -1, (0, 0, 0), (0, 0, 0), (0, 0, 1), d, 1.0))
    return out


def test_one_pass_queries_equal_the_separate_ones():
    rng = np.random.default_rng(5)
    robot = SimpleNamespace(_link_part={2: 0, 5: 1})
    for n in (0, 1, 3, 8, 30):
        for _ in range(20):
            c = Contacts(_rows(rng, n))
            assert c.bodies_within_both(TOUCH, DEEP) == (c.bodies_within(TOUCH), c.bodies_within(DEEP))
            assert c.links_within_both(TOUCH, DEEP) == (c.links_within(TOUCH), c.links_within(DEEP))
            box = GripperBody.pads_and_parts(None, c, TOUCH, DEEP)
            assert box == (GripperBody.pad_bodies(None, c, TOUCH), GripperBody.link_contacts(None, c, DEEP))
            hand = RobotGripperBody.pads_and_parts(robot, c, TOUCH, DEEP)
            assert hand == (RobotGripperBody.pad_bodies(robot, c, TOUCH),
                            RobotGripperBody.link_contacts(robot, c, DEEP))
    # the thresholds split the rows: something near but not deep, and something deep
    c = Contacts(_rows(np.random.default_rng(1), 30))
    near, deep = c.bodies_within_both(TOUCH, DEEP)
    assert deep and deep <= near and near - deep
