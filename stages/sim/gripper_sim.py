"""The parallel-jaw gripper as a pybullet body: a box preset (``GripperBody``, from a
``GripperSpec``) or a hand from its robot description (``RobotGripperBody``, from a
``GripperModel``: its convex pieces, its joints, ``<mimic>`` enforced by gear constraints).
``gripper_body`` picks one; both have the interface the grasp trial uses.

For the box preset:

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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from homegrasp.pipeline.io.meshes import write_obj
from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.tolerances import MIN_OPENING_RATE
from homegrasp.stages.sim.gripper_model import GripperModel
from homegrasp.stages.sim.physics import Contacts, PhysicsWorld, matrix_to_pose, rotations_to_quats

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



def _load_parked(world: PhysicsWorld, urdf_text: Callable[[Path], str]) -> int:
    """Load the URDF ``urdf_text(folder)`` writes (its meshes go into the temporary ``folder``)
    at ``PARK_POSITION``, out of every scene; returns the body id."""
    with tempfile.TemporaryDirectory(prefix="homegrasp_gripper_") as tmp:
        path = Path(tmp) / "gripper.urdf"
        path.write_text(urdf_text(Path(tmp)))
        park = np.eye(4)
        park[:3, 3] = PARK_POSITION
        return world.load_urdf(path, park)

class _CarriedBody:
    """What both gripper bodies share: a body carried by a fixed constraint to its base.

    ``_carry`` creates that constraint (parked at ``PARK_POSITION``) once the body is loaded
    and its joints are set up, and the drive state ``drive_to`` reuses between steps.
    """

    world: PhysicsWorld
    client: Any
    body: int

    def _carry(self, constraint_max_force_n: float) -> None:
        client = self.client
        self.constraint = client.createConstraint(self.body, -1, -1, -1, client.JOINT_FIXED, [0, 0, 0],
                                                  [0, 0, 0], PARK_POSITION)
        client.changeConstraint(self.constraint, PARK_POSITION, [0, 0, 0, 1], maxForce=constraint_max_force_n)
        self._constraint_force = constraint_max_force_n
        self._change_constraint = client.changeConstraint  # looked up once: BulletClient wraps every access
        self._joint_states = self.world.calls.joint_states
        self._drive_rotation: bytes = b""
        self._drive_quat: list[float] = [0.0, 0.0, 0.0, 1.0]
        self._prepared: dict[bytes, list[float]] = {}  # TCP rotation bytes -> drive quaternion

    def _drive_rotations(self, R_world_tcp: np.ndarray) -> np.ndarray:
        """(m, 3, 3) the rotations whose quaternions ``drive_quaternion`` sends for the TCP
        rotations (m, 3, 3)."""
        raise NotImplementedError

    def prepare_rotations(self, T_world_tcp: np.ndarray) -> None:
        """Convert the rotations of the (m, 4, 4) TCP poses the next trials teleport to and drive
        with in one batch (``rotations_to_quats``: the numbers ``drive_quaternion`` would compute
        for each); replaces the previous batch."""
        T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
        quats = rotations_to_quats(self._drive_rotations(T[:, :3, :3]))
        self._prepared = {R.tobytes(): q for R, q in zip(T[:, :3, :3], quats, strict=True)}


class GripperBody(_CarriedBody):
    """A loaded gripper: pose via a fixed constraint, fingers via velocity motors.

    Joints 0 and 1 are the two fingers; the palm is link -1.
    """

    def __init__(self, world: PhysicsWorld, spec: GripperSpec, friction: float, max_force_n: float,
                 constraint_max_force_n: float):
        self.world = world
        self.client = world.client
        self.spec = spec
        self.max_force_n = float(max_force_n)
        self.body = _load_parked(world, lambda folder: gripper_urdf(spec))
        for link in (-1, 0, 1):
            world.set_friction(self.body, friction, 0.001, 0.001, link=link)
        self._carry(constraint_max_force_n)
        self._pad_joints = [0, 1]

    # -- pose ---------------------------------------------------------------------------------
    def teleport(self, T_world_tcp: np.ndarray, opening_m: float | None = None) -> None:
        """Place the gripper (and its constraint target) at a pose, fingers at ``opening_m`` (default open)."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        pos, quat = T[:3, 3].tolist(), self.drive_quaternion(T)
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
        self.drive_position(T[:3, 3].tolist(), self.drive_quaternion(T))

    def drive_quaternion(self, T_world_tcp: np.ndarray) -> list[float]:
        """The xyzw quaternion ``drive_to`` (and ``teleport``) sends for the rotation of
        ``T_world_tcp``: ``matrix_to_pose``'s, converted once per rotation (a trial teleports
        and lifts with one rotation; the approach drives with it every step). A shared list:
        do not modify it."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        key = T[:3, :3].tobytes()
        if key != self._drive_rotation:
            quat = self._prepared.get(key)
            self._drive_rotation, self._drive_quat = key, matrix_to_pose(T)[1] if quat is None else quat
        return self._drive_quat

    def _drive_rotations(self, R_world_tcp: np.ndarray) -> np.ndarray:
        """The box gripper's base frame is its TCP frame: the TCP rotations themselves."""
        return R_world_tcp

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

    # -- what the trial reads -------------------------------------------------------------------
    @property
    def max_opening_m(self) -> float:
        return self.spec.max_opening_m

    def grip_for(self, width_m: float | None) -> None:
        """Set the grip force for a grasp of ``width_m``: the box pads push with the grip force
        at any opening, so nothing changes."""

    def pad_bodies(self, contacts: Contacts, distance: float) -> set[tuple[int, int]]:
        """(pad 0/1, other body) of the gripper's ``contacts`` closer than ``distance`` (m)."""
        return pad_bodies(contacts, distance)

    def link_contacts(self, contacts: Contacts, distance: float) -> set[tuple[int, int]]:
        """(part, other body) of the contacts closer than ``distance``: part 0/1 the pads (as in
        ``pad_bodies``), any other value a part that holds nothing (the palm: -1)."""
        return contacts.links_within(distance)

    def pads_and_parts(self, contacts: Contacts, touch: float, deep: float
                       ) -> tuple[set[tuple[int, int]], set[tuple[int, int]]]:
        """(``pad_bodies(contacts, touch)``, ``link_contacts(contacts, deep)``) from one pass
        over the rows (the lift's retreat watch asks for both every step)."""
        near, deep_links = contacts.links_within_both(touch, deep)
        return {(link, body) for link, body in near if link >= 0}, deep_links


# ---------------------------------------------------------------------------------------------
# A hand from its robot description
ROBOT_LINK_MASS_KG = 0.05
ROBOT_BASE_MASS_KG = 0.3
INERTIA_CUBE_EDGE_M = 0.04      # each link's inertia: that of a solid cube of this edge (the hand is carried by a constraint)
HULL_MARGIN_M = 0.001         # pybullet rounds a URDF mesh hull by 1 mm outside it (measured: pads stop 1 mm short)
MIMIC_MAX_FORCE_N = 1000.0      # gear constraints that enforce <mimic>: far above any grip effort
MIMIC_ERP = 0.8                 # their position error corrected per step (pybullet: none by default, so they drift)
PASSIVE_HOLD_FORCE = 100.0      # a movable joint that neither drives nor mimics is held at its rest value
NON_PAD_PART = -1               # what link_contacts reports for a link that is not a pad


def _origin_xml(T: np.ndarray) -> str:
    rpy = trimesh.transformations.euler_from_matrix(T, "sxyz")
    x, y, z = T[:3, 3]
    return f'<origin xyz="{x:.9g} {y:.9g} {z:.9g}" rpy="{rpy[0]:.9g} {rpy[1]:.9g} {rpy[2]:.9g}"/>'


def inset_hull(vertices: np.ndarray, margin_m: float) -> np.ndarray:
    """(k', 3) vertices of the convex piece ``vertices`` (k, 3) with every face moved ``margin_m``
    inwards, so that pybullet's rounding by that margin gives the piece back (to its rounded
    corners). A piece thinner than twice the margin is kept as it is."""
    hull = ConvexHull(vertices)
    eq = hull.equations.copy()                 # n . x + d <= 0 inside
    eq[:, 3] += margin_m
    centre = np.asarray(vertices, dtype=np.float64).mean(axis=0)
    if np.any(eq[:, :3] @ centre + eq[:, 3] >= 0.0):
        return np.asarray(vertices, dtype=np.float64)
    try:
        return HalfspaceIntersection(eq, centre).intersections
    except QhullError:
        return np.asarray(vertices, dtype=np.float64)


def hand_urdf(model: GripperModel, folder: Path) -> str:
    """URDF text of a hand from its description with the model's convex pieces as collision
    geometry (one OBJ per link in ``folder``, one named block per piece: pybullet makes each
    block a convex shape, rounded by ``HULL_MARGIN_M``, so each piece is written inset by that
    margin and the simulated hand is the model's hand), the description's joints
    (no ``<mimic>``: ``RobotGripperBody`` enforces it), inertia placeholders at the link origins
    (so pybullet's base frame is the root link's frame)."""
    desc = model.description
    parts = [f'<?xml version="1.0"?><robot name="{desc.name}">']
    for name in desc.links:
        pieces = [p.vertices for p in model.pieces_local if p.link == name]
        mass = ROBOT_BASE_MASS_KG if name == desc.root else ROBOT_LINK_MASS_KG
        inertia = mass * INERTIA_CUBE_EDGE_M**2 / 6.0  # a solid cube of that mass about its centre
        body = [f'<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="{mass}"/>'
                f'<inertia ixx="{inertia}" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"/></inertial>']
        if pieces:
            path = folder / f"link_{len(parts)}.obj"
            inset = [inset_hull(v, HULL_MARGIN_M) for v in pieces]
            write_obj(path, [(v, ConvexHull(v).simplices) for v in inset], names=[f"piece_{i}" for i in range(len(inset))])
            body.append(f'<collision><origin xyz="0 0 0"/><geometry><mesh filename="{path.name}"/></geometry></collision>')
        parts.append("".join(body) + "</link>")
    for j in desc.joints.values():
        ax = " ".join(f"{a:.9g}" for a in j.axis)
        limit = ""
        if j.type in ("revolute", "prismatic"):
            limit = f'<limit lower="{j.lower or 0.0:.9g}" upper="{j.upper or 0.0:.9g}" effort="1000" velocity="10"/>'
        parts.append(f'<joint name="{j.name}" type="{j.type}"><parent link="{j.parent}"/><child link="{j.child}"/>'
                     f'{_origin_xml(j.T_parent_joint)}<axis xyz="{ax}"/>{limit}</joint>')
    parts.append("</robot>")
    return "".join(parts)


class RobotGripperBody(_CarriedBody):
    """A hand from its robot description in pybullet, with ``GripperBody``'s interface.

    Poses given to it are the *open* hand's TCP (``GripperModel.T_tcp_open`` of the grasp
    width, applied by the grasp tester): the root link is placed at
    T_world_tcp · inv(T_base_tcp(max_opening)) · T_base_root and carried by a fixed
    constraint. The opening joints are velocity motors whose force limit is
    ``driving_effort(max_force_n, grasp width)`` (the grip force at the pads); every
    ``<mimic>`` joint follows its source through a gear constraint (pybullet ignores
    ``<mimic>``), and the joint values are set from the model whenever the hand is placed.
    ``pad_states`` reports the opening of the driving joint as two equal pad travels, so the
    trial's phases read it as they read the box gripper's pads.
    """

    def __init__(self, world: PhysicsWorld, model: GripperModel, friction: float, max_force_n: float,
                 constraint_max_force_n: float):
        self.world = world
        client = self.client = world.client
        self.model = model
        self.max_force_n = float(max_force_n)
        self.body = _load_parked(world, lambda folder: hand_urdf(model, folder))
        desc = model.description
        T_base_root = model.link_poses(model.q_lower)[desc.root]
        self._T_tcp_root = np.linalg.inv(model.T_base_tcp(model.max_opening_m)) @ T_base_root
        self._T_root_tcp = np.linalg.inv(self._T_tcp_root)
        index: dict[str, int] = {}
        link_index: dict[str, int] = {desc.root: -1}
        for j in range(client.getNumJoints(self.body)):
            info = client.getJointInfo(self.body, j)
            index[info[1].decode()] = j
            link_index[info[12].decode()] = j
        self._link_part = {link_index[ln]: side for side, ln in enumerate(model.pad_links)}
        for link in link_index.values():
            world.set_friction(self.body, friction, 0.001, 0.001, link=link)
        self._drive = [index[jn] for jn in model.opening_joints]
        self._joint_index = {name: index[name] for name in model.joint_values(0.0) if name in index}
        movable = [i for i in self._joint_index.values() if i not in self._drive]
        client.setJointMotorControlArray(self.body, movable, client.VELOCITY_CONTROL, forces=[0.0] * len(movable))
        self._mimics: list[int] = []
        source = model.opening_joints[0]
        for name, (a, b) in model.joint_affine.items():
            if name in model.opening_joints or name not in index:
                continue
            if a == 0.0:  # passive: held where the model keeps it
                client.setJointMotorControl2(self.body, index[name], client.POSITION_CONTROL, targetPosition=b,
                                             force=PASSIVE_HOLD_FORCE)
                continue
            # gear: q_source + ratio * q_mimic = target, with q_mimic = a q_source + b
            c = client.createConstraint(self.body, index[source], self.body, index[name], client.JOINT_GEAR,
                                        [1, 0, 0], [0, 0, 0], [0, 0, 0])
            client.changeConstraint(c, gearRatio=-1.0 / a, relativePositionTarget=-b / a, maxForce=MIMIC_MAX_FORCE_N,
                                    erp=MIMIC_ERP)
            self._mimics.append(c)
        self._carry(constraint_max_force_n)
        self._drive_offset = np.zeros(3)
        self._sign = 1.0 if model.closes_with_increasing_q else -1.0   # +1: q grows as the jaws close
        self.grip_for(None)

    @property
    def max_opening_m(self) -> float:
        return self.model.max_opening_m

    # -- pose ---------------------------------------------------------------------------------
    def _root_pose(self, T_world_tcp: np.ndarray) -> tuple[list[float], list[float]]:
        return matrix_to_pose(np.asarray(T_world_tcp, dtype=np.float64) @ self._T_tcp_root)

    def teleport(self, T_world_tcp: np.ndarray, opening_m: float | None = None) -> None:
        """Place the open hand's TCP at ``T_world_tcp`` with the jaws at ``opening_m`` (default open)."""
        pos, quat = self._root_pose(T_world_tcp)
        self.client.resetBasePositionAndOrientation(self.body, pos, quat)
        self.client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        w = self.model.max_opening_m if opening_m is None else opening_m
        for name, value in self.model.joint_positions(w).items():
            if name in self._joint_index:
                self.client.resetJointState(self.body, self._joint_index[name], value, 0.0)
        self.client.changeConstraint(self.constraint, pos, quat, maxForce=self._constraint_force)

    def drive_to(self, T_world_tcp: np.ndarray) -> None:
        """Move the constraint target so the open hand's TCP goes to ``T_world_tcp``."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        quat = self.drive_quaternion(T)
        self.drive_position(T[:3, 3].tolist(), quat)

    def drive_quaternion(self, T_world_tcp: np.ndarray) -> list[float]:
        """The xyzw quaternion of the root for the TCP rotation of ``T_world_tcp`` (kept with the
        TCP-to-root offset for the following ``drive_position`` calls)."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        key = T[:3, :3].tobytes()
        if key != self._drive_rotation:
            R = T[:3, :3]
            self._drive_rotation = key
            self._drive_offset = R @ self._T_tcp_root[:3, 3]
            quat = self._prepared.get(key)
            self._drive_quat = quat if quat is not None else rotations_to_quats(self._drive_rotations(R[None]))[0]
        return self._drive_quat

    def _drive_rotations(self, R_world_tcp: np.ndarray) -> np.ndarray:
        """The root's rotations: each TCP rotation times the TCP-to-root rotation (one product
        per pose, as the root's pose is computed)."""
        return np.stack([R @ self._T_tcp_root[:3, :3] for R in R_world_tcp])

    def drive_position(self, position: list[float], quat_xyzw: list[float]) -> None:
        """Move the constraint target: the TCP to ``position`` with the rotation of the last
        ``drive_quaternion``."""
        p = (np.asarray(position, dtype=np.float64) + self._drive_offset).tolist()
        self._change_constraint(self.constraint, p, quat_xyzw, maxForce=self._constraint_force)

    # -- jaws ---------------------------------------------------------------------------------
    def grip_for(self, width_m: float | None) -> None:
        """Set the motors' effort to squeeze with ``max_force_n`` at the pads for a grasp of
        ``width_m`` (default: the widest opening; ``GripperModel.driving_effort``)."""
        w = self.model.max_opening_m if width_m is None else min(max(float(width_m), self.model.min_opening_m),
                                                                 self.model.max_opening_m)
        self._effort = self.model.driving_effort(self.max_force_n, w)
        self._rate = max(self.model.opening_rate(w), MIN_OPENING_RATE)

    def _motors(self, pad_speed_m_s: float) -> None:
        qdot = self._sign * 2.0 * pad_speed_m_s / self._rate
        n = len(self._drive)
        self.client.setJointMotorControlArray(self.body, self._drive, self.client.VELOCITY_CONTROL,
                                              targetVelocities=[qdot] * n, forces=[self._effort] * n)

    def hold_open(self) -> None:
        """Motors push the jaws towards their open limit (≤ the grip effort)."""
        self._motors(-0.1)

    def close(self, speed_m_s: float) -> None:
        """Motors close the jaws, each pad at about ``speed_m_s``, with at most the grip effort."""
        self._motors(speed_m_s)

    def pad_states(self) -> tuple[float, float, float, float]:
        """(q0, q1, v0, v1) as ``GripperBody.pad_states``: each pad's travel (m) is half the
        closing from the widest opening, its speed half the closing speed (m/s)."""
        (q, v), = self._joint_states(self.body, self._drive[:1])
        travel = 0.5 * (self.model.max_opening_m - float(self.model.opening_of(q)))
        speed = 0.5 * self._sign * v * self._rate
        return travel, travel, speed, speed

    def tcp_pose(self) -> np.ndarray:
        """The open hand's TCP frame (world) from the root's pose."""
        return self.world.pose(self.body) @ self._T_root_tcp

    # -- what the trial reads -------------------------------------------------------------------
    def pad_bodies(self, contacts: Contacts, distance: float) -> set[tuple[int, int]]:
        """(pad 0/1, other body) of the hand's ``contacts`` closer than ``distance`` (m)."""
        part = self._link_part
        return {(part[link], body) for link, body in contacts.links_within(distance) if link in part}

    def link_contacts(self, contacts: Contacts, distance: float) -> set[tuple[int, int]]:
        """(part, other body): part 0/1 a pad, ``NON_PAD_PART`` any other link of the hand."""
        part = self._link_part
        return {(part.get(link, NON_PAD_PART), body) for link, body in contacts.links_within(distance)}

    def pads_and_parts(self, contacts: Contacts, touch: float, deep: float
                       ) -> tuple[set[tuple[int, int]], set[tuple[int, int]]]:
        """(``pad_bodies(contacts, touch)``, ``link_contacts(contacts, deep)``) from one pass over the rows."""
        near, deep_links = contacts.links_within_both(touch, deep)
        part = self._link_part
        return ({(part[link], body) for link, body in near if link in part},
                {(part.get(link, NON_PAD_PART), body) for link, body in deep_links})


def gripper_body(world: PhysicsWorld, hand: GripperModel, friction: float, max_force_n: float,
                 constraint_max_force_n: float) -> GripperBody | RobotGripperBody:
    """The pybullet body of ``hand``: the box gripper for a box preset, else the description's hand."""
    if hand.spec is not None:
        return GripperBody(world, hand.spec, friction, max_force_n, constraint_max_force_n)
    return RobotGripperBody(world, hand, friction, max_force_n, constraint_max_force_n)
