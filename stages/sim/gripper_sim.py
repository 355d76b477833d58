"""The parallel-jaw gripper as a pybullet body, built from a ``GripperSpec``.

The body's base frame *is* the TCP frame of ``schemas/gripper.py`` (x closing axis,
z approach), so its base pose is T_world_tcp. The palm is the base link; each
finger pad is a link on a prismatic joint that closes along ±x, driven by a
velocity motor whose force limit is the grip force (PLATFORM_NOTES: a velocity
motor with force=5 pushes with 5 N once blocked). The whole gripper is carried by
a fixed constraint to the world, moved along the approach and the lift.

The world is a ``stages.sim.physics.PhysicsWorld``, which decodes the engine's rows
(contacts, joint states); what they mean for the gripper (pads, pad travel) is read here.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from homegrasp.schemas.gripper import GripperSpec
from homegrasp.stages.sim.physics import Contacts, PhysicsWorld, matrix_to_pose

PALM_MASS_KG = 0.3
FINGER_MASS_KG = 0.05
PARK_POSITION = (0.0, 0.0, -50.0)  # far below the floor: the idle gripper touches nothing


def pad_bodies(contacts: Contacts, distance: float) -> set[tuple[int, int]]:
    """(pad link 0/1, other body) of the gripper's contacts closer than ``distance`` (m); the
    palm (link -1) is left out."""
    return {(link, body) for link, body in contacts.links_within(distance) if link >= 0}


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
        self._joint_states = world.calls.joint_states
        self._pad_joints = [0, 1]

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
            self._drive_rotation, self._drive_quat = key, self.drive_quaternion(T)
        self.drive_position(T[:3, 3].tolist(), self._drive_quat)

    def drive_quaternion(self, T_world_tcp: np.ndarray) -> list[float]:
        """The xyzw quaternion ``drive_to`` sends for the rotation of ``T_world_tcp``."""
        return matrix_to_pose(np.asarray(T_world_tcp, dtype=np.float64))[1]

    def drive_position(self, position: list[float], quat_xyzw: list[float]) -> None:
        """Move the constraint target to a position list and a quaternion from
        ``drive_quaternion`` (a motion of many steps with one rotation)."""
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

    def pad_states(self) -> tuple[float, float, float, float]:
        """(q0, q1, v0, v1): travel of each pad (m; 0 = fully open, the opening is
        ``max_opening_m - q0 - q1``) and its speed (m/s), after the last step."""
        (q0, v0), (q1, v1) = self._joint_states(self.body, self._pad_joints)
        return q0, q1, v0, v1

    def tcp_pose(self) -> np.ndarray:
        return self.world.pose(self.body)
