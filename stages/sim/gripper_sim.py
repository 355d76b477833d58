"""The parallel-jaw gripper as a pybullet body, built from a ``GripperSpec``.

The body's base frame *is* the TCP frame of ``schemas/gripper.py`` (x closing axis,
z approach), so its base pose is T_world_tcp. The palm is the base link; each
finger pad is a link on a prismatic joint that closes along ±x, driven by a
velocity motor whose force limit is the grip force (PLATFORM_NOTES: a velocity
motor with force=5 pushes with 5 N once blocked). The whole gripper is carried by
a fixed constraint to the world, moved along the approach and the lift.

The world is a ``stages.physics.PhysicsWorld``. The engine tuples the grasp test
needs beyond that wrapper (contact rows with link ids and distances, joint states,
mass and inertia) are decoded here, in one place.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from homegrasp.schemas.gripper import GripperSpec
from homegrasp.stages.sim.physics import PhysicsWorld, matrix_to_pose

PALM_MASS_KG = 0.3
FINGER_MASS_KG = 0.05
PARK_POSITION = (0.0, 0.0, -50.0)  # far below the floor: the idle gripper touches nothing


@dataclass(frozen=True)
class Contacts:
    """Decoded ``getContactPoints`` rows of one body A (one per contact point).

    link_a: (m,) int32 link of body A (-1 = base); body_b: (m,) int32 the other body;
    distance: (m,) float64 metres (negative = penetration).
    """

    link_a: np.ndarray
    body_b: np.ndarray
    distance: np.ndarray


def contact_points(client, body_a: int) -> Contacts:
    """Contact points of ``body_a`` with everything, decoded."""
    pts = client.getContactPoints(bodyA=body_a)
    if not pts:
        z_i = np.zeros(0, np.int32)
        return Contacts(z_i, z_i, np.zeros(0))
    # Row layout (pybullet 3.2): flag, bodyA, bodyB, linkA, linkB, posA, posB, normalB, distance, normalForce, ...
    arr = np.array([(p[3], p[2], p[8]) for p in pts], dtype=np.float64)
    return Contacts(arr[:, 0].astype(np.int32), arr[:, 1].astype(np.int32), arr[:, 2])


def has_mesh_shape(client, body: int, link: int = -1) -> bool:
    """Does any collision shape of the link come from a mesh (pybullet grows those by a margin)?"""
    # Row layout: body, link, geometryType, dimensions, filename, localPos, localOrn.
    return any(int(row[2]) == client.GEOM_MESH for row in client.getCollisionShapeData(body, link))


def _box_link_xml(name: str, size, center, mass: float) -> str:
    sx, sy, sz = size
    cx, cy, cz = center
    ixx = mass * (sy * sy + sz * sz) / 12.0
    iyy = mass * (sx * sx + sz * sz) / 12.0
    izz = mass * (sx * sx + sy * sy) / 12.0
    geom = f'<geometry><box size="{sx:.6f} {sy:.6f} {sz:.6f}"/></geometry>'
    origin = f'<origin xyz="{cx:.6f} {cy:.6f} {cz:.6f}"/>'
    return (f'<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx:.3e}" iyy="{iyy:.3e}" izz="{izz:.3e}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<collision>{origin}{geom}</collision><visual>{origin}{geom}</visual></link>')


def gripper_urdf(spec: GripperSpec) -> str:
    """URDF text of the gripper: palm base (TCP frame) + two prismatic finger links.

    Finger joint q ∈ [0, max_opening/2] is the closing travel of one pad; q = 0 is
    fully open, the opening is ``max_opening_m - q1 - q2``.
    """
    palm, f1, f2 = spec.boxes()  # fully open
    half = 0.5 * spec.max_opening_m
    # Base inertial origin at the TCP so that the base pose pybullet reports is T_world_tcp.
    parts = ['<?xml version="1.0"?><robot name="gripper">',
             _box_link_xml("palm", palm.size, palm.center, PALM_MASS_KG)]
    for i, (box, axis) in enumerate(((f1, "1 0 0"), (f2, "-1 0 0"))):
        parts.append(_box_link_xml(f"finger_{i}", box.size, (0.0, 0.0, 0.0), FINGER_MASS_KG))
        cx, cy, cz = box.center
        parts.append(f'<joint name="finger_joint_{i}" type="prismatic"><parent link="palm"/>'
                     f'<child link="finger_{i}"/><origin xyz="{cx:.6f} {cy:.6f} {cz:.6f}"/>'
                     f'<axis xyz="{axis}"/><limit lower="0" upper="{half:.6f}" effort="100" velocity="1"/></joint>')
    parts.append("</robot>")
    return "".join(parts)


class GripperBody:
    """A loaded gripper: pose via a fixed constraint, fingers via velocity motors.

    Joints 0 and 1 are the two fingers; the palm is link -1.
    """

    def __init__(self, world: PhysicsWorld, spec: GripperSpec, friction: float, max_force_n: float,
                 constraint_max_force_n: float):
        self.world = world
        client = self.client = world.client
        self.spec = spec
        self.max_force_n = float(max_force_n)
        with tempfile.TemporaryDirectory(prefix="homegrasp_gripper_") as tmp:
            path = Path(tmp) / "gripper.urdf"
            path.write_text(gripper_urdf(spec))
            park = np.eye(4)
            park[:3, 3] = PARK_POSITION
            self.body = world.load_urdf(path, park)
        for link in (-1, 0, 1):
            world.set_friction(self.body, friction, 0.001, 0.001, link=link)
        self.constraint = client.createConstraint(self.body, -1, -1, -1, client.JOINT_FIXED, [0, 0, 0],
                                                  [0, 0, 0], PARK_POSITION)
        client.changeConstraint(self.constraint, PARK_POSITION, [0, 0, 0, 1], maxForce=constraint_max_force_n)
        self._constraint_force = constraint_max_force_n
        self._change_constraint = client.changeConstraint  # looked up once: BulletClient wraps every access
        self._drive_rotation: bytes = b""
        self._drive_quat: list[float] = [0.0, 0.0, 0.0, 1.0]

    # -- pose ---------------------------------------------------------------------------------
    def teleport(self, T_world_tcp: np.ndarray, opening_m: float | None = None) -> None:
        """Place the gripper (and its constraint target) at a pose, fingers at ``opening_m`` (default open)."""
        pos, quat = matrix_to_pose(T_world_tcp)
        self.client.resetBasePositionAndOrientation(self.body, pos, quat)
        self.client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        w = self.spec.max_opening_m if opening_m is None else opening_m
        q = 0.5 * (self.spec.max_opening_m - w)
        for j in (0, 1):
            self.client.resetJointState(self.body, j, q, 0.0)
        self.client.changeConstraint(self.constraint, pos, quat, maxForce=self._constraint_force)

    def drive_to(self, T_world_tcp: np.ndarray) -> None:
        """Move the constraint target (the gripper follows during the next steps).

        Approach and lift call this every step with one rotation: its quaternion is
        converted once and reused (the same numbers ``matrix_to_pose`` gives)."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        key = T[:3, :3].tobytes()
        if key != self._drive_rotation:
            self._drive_rotation, self._drive_quat = key, matrix_to_pose(T)[1]
        self._change_constraint(self.constraint, T[:3, 3].tolist(), self._drive_quat,
                                maxForce=self._constraint_force)

    def drive_quaternion(self, T_world_tcp: np.ndarray) -> list[float]:
        """The xyzw quaternion ``drive_to`` sends for the rotation of ``T_world_tcp``."""
        return matrix_to_pose(np.asarray(T_world_tcp, dtype=np.float64))[1]

    def drive_position(self, position: list[float], quat_xyzw: list[float]) -> None:
        """``drive_to`` with the target given as a position list and a quaternion from
        ``drive_quaternion`` (for a motion of many steps with one rotation)."""
        self._change_constraint(self.constraint, position, quat_xyzw, maxForce=self._constraint_force)

    # -- fingers ------------------------------------------------------------------------------
    def hold_open(self) -> None:
        """Motors push the pads towards their open limit (≤ grip force)."""
        self.client.setJointMotorControlArray(self.body, [0, 1], self.client.VELOCITY_CONTROL,
                                              targetVelocities=[-0.1, -0.1],
                                              forces=[self.max_force_n, self.max_force_n])

    def close(self, speed_m_s: float) -> None:
        """Motors drive both pads inwards at ``speed_m_s`` with at most the grip force each."""
        self.client.setJointMotorControlArray(self.body, [0, 1], self.client.VELOCITY_CONTROL,
                                              targetVelocities=[speed_m_s, speed_m_s],
                                              forces=[self.max_force_n, self.max_force_n])

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """(2,) pad travel q (m) and (2,) pad speed (m/s); q = 0 is fully open."""
        states = self.client.getJointStates(self.body, [0, 1])
        return (np.array([s[0] for s in states], dtype=np.float64),
                np.array([s[1] for s in states], dtype=np.float64))

    def tcp_pose(self) -> np.ndarray:
        return self.world.pose(self.body)

    def contacts(self) -> Contacts:
        return contact_points(self.client, self.body)
