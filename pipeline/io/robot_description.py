"""Robot descriptions (URDF, xacro) read into links, joints and collision geometry.

``read_robot_description(path, search, xacro_args)`` expands a ``.xacro`` file with the
``xacro`` package (``$(find pkg)`` resolved on ``search``, see ``ros_packages``), parses
the URDF and returns a ``RobotDescription``: every link with its ``<collision>``
geometry (meshes resolved to files: ``package://``, ``file://``, relative paths), every
joint with type, origin, axis, limits and ``<mimic>``. Lengths in metres, angles in
radians, every pose a (4, 4) float64 ``T_parent_child``.

Bad input raises ``RobotDescriptionError`` with the file and what is wrong (xacro
errors, unparsable XML, a joint naming an unknown link, a missing mesh file, ...).
"""

from __future__ import annotations

import hashlib
import json
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
import xacro
from xacro import substitution_args

from homegrasp.pipeline.io.furniture import resolve_uri
from homegrasp.pipeline.io.meshes import files_sha256
from homegrasp.pipeline.io.ros_packages import PackageNotFound, find_ros_package, package_search_path
from homegrasp.schemas.gripper import RobotGripperSpec
from homegrasp.schemas.tolerances import AXIS_NORM_MIN

__all__ = ["RobotDescriptionError", "CollisionGeometry", "Link", "Joint", "Mimic", "RobotDescription",
           "JOINT_TYPES", "expand_xacro", "parse_urdf", "read_robot_description", "resolve_description_path",
           "description_digest", "gripper_identity"]

JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic")
GEOMETRY_KINDS = ("mesh", "box", "cylinder", "sphere")


class RobotDescriptionError(ValueError):
    """A robot description that cannot be read as asked; the message names the file and the fault."""


@dataclass(frozen=True)
class CollisionGeometry:
    """One ``<collision>`` of a link: ``kind`` in GEOMETRY_KINDS, its (4, 4) pose in the link
    frame, and per kind: ``path`` + ``scale`` (3,) (mesh), ``size`` (3,) (box, full extents),
    ``radius`` (cylinder, sphere), ``length`` (cylinder, along the geometry's z)."""

    kind: str
    T_link_geom: np.ndarray
    path: Path | None = None
    scale: np.ndarray | None = None
    size: np.ndarray | None = None
    radius: float = 0.0
    length: float = 0.0


@dataclass(frozen=True)
class Link:
    name: str
    collisions: tuple[CollisionGeometry, ...] = ()


@dataclass(frozen=True)
class Mimic:
    """``q = multiplier * q_joint + offset``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Joint:
    """A joint: ``T_parent_joint`` (4, 4) the joint frame in the parent link's frame (the child
    link's frame at q = 0); ``axis`` (3,) unit vector in the joint frame; limits in rad or m
    (``lower``/``upper`` None when the URDF gives none, e.g. a continuous joint)."""

    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    mimic: Mimic | None = None


@dataclass(frozen=True)
class RobotDescription:
    """Links and joints of one URDF. ``root`` is the one link that is no joint's child;
    ``source`` the file read; ``urdf`` the (expanded) URDF text."""

    name: str
    links: dict[str, Link]
    joints: dict[str, Joint]
    root: str
    source: Path
    urdf: str = field(repr=False, default="")

    def chain(self, link: str) -> list[Joint]:
        """The joints from the root to ``link``, root first."""
        by_child = {j.child: j for j in self.joints.values()}
        out: list[Joint] = []
        while link != self.root:
            j = by_child[link]
            out.append(j)
            link = j.parent
        return out[::-1]


# ---------------------------------------------------------------- xacro

_XACRO_LOCK = threading.Lock()  # xacro keeps its state (file stack, arguments) in module globals


def _xacro_process(path: Path, search: tuple[Path, ...], args: dict[str, str]) -> str:
    """Run xacro on ``path`` with ``$(find pkg)`` answered from ``search``.

    xacro answers ``$(find pkg)`` through ``xacro.substitution_args._eval_find`` (a call of
    ``ament_index_python``, which needs a ROS installation) and offers no public hook to
    replace it, so this function swaps that module attribute (and the ``find`` of
    ``$(eval ...)``) for the duration of one expansion, under a lock, and restores it.
    This is the only place homegrasp touches xacro's internals.
    """
    def find(pkg: str) -> str:
        return str(find_ros_package(pkg, search))

    with _XACRO_LOCK:
        saved = substitution_args._eval_find, substitution_args._eval_dict.get("find")
        substitution_args._eval_find = find
        substitution_args._eval_dict["find"] = find
        try:
            doc = xacro.process_file(str(path), mappings=dict(args))
            return doc.toprettyxml(indent="  ")
        finally:
            substitution_args._eval_find, substitution_args._eval_dict["find"] = saved


def expand_xacro(path: Path, search: tuple[Path, ...], args: dict[str, str] | None = None) -> str:
    """The URDF text of the xacro file ``path`` (``args``: its ``<xacro:arg>`` values).

    Raises RobotDescriptionError with xacro's message (an include that is not found, a
    package not on ``search``, an undefined property or argument, ...)."""
    try:
        return _xacro_process(Path(path), tuple(search), args or {})
    except PackageNotFound as exc:
        raise RobotDescriptionError(f"{Path(path).name}: {exc}") from None
    except Exception as exc:  # xacro raises XacroException, ExpatError, NameError, ... from the file's content
        cause = getattr(exc, "exc", None)
        if isinstance(cause, PackageNotFound):
            raise RobotDescriptionError(f"{Path(path).name}: {cause}") from None
        raise RobotDescriptionError(f"xacro could not expand {Path(path).name}: {type(exc).__name__}: {exc}") from None


# ---------------------------------------------------------------- URDF


def _floats(text: str | None, n: int, what: str, default: str) -> np.ndarray:
    parts = (text if text is not None else default).split()
    try:
        v = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise RobotDescriptionError(f"{what}: not {n} numbers: {text!r}") from None
    if len(v) != n or not np.all(np.isfinite(v)):
        raise RobotDescriptionError(f"{what}: not {n} finite numbers: {text!r}")
    return v


def _origin(elem: ET.Element | None, what: str) -> np.ndarray:
    """(4, 4) of an ``<origin xyz rpy>`` child (rpy: fixed-axis roll, pitch, yaw as URDF defines)."""
    org = elem.find("origin") if elem is not None else None
    if org is None:
        return np.eye(4)
    rpy = _floats(org.get("rpy"), 3, f"{what} origin rpy", "0 0 0")
    T = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
    T[:3, 3] = _floats(org.get("xyz"), 3, f"{what} origin xyz", "0 0 0")
    return T


def _geometry(coll: ET.Element, link: str, base_dir: Path, search: tuple[Path, ...]) -> CollisionGeometry:
    what = f"link {link!r} collision"
    geom = coll.find("geometry")
    shape = next(iter(geom), None) if geom is not None else None
    if shape is None or shape.tag not in GEOMETRY_KINDS:
        tag = None if shape is None else shape.tag
        raise RobotDescriptionError(f"{what}: geometry {tag!r} is none of {GEOMETRY_KINDS}")
    T = _origin(coll, what)
    if shape.tag == "mesh":
        uri = shape.get("filename")
        if not uri:
            raise RobotDescriptionError(f"{what}: mesh without filename")
        try:
            path = resolve_uri(uri, base_dir, search)
        except FileNotFoundError as exc:
            raise RobotDescriptionError(f"{what}: collision mesh missing: {exc}") from None
        scale = shape.get("scale") or "1 1 1"
        s = _floats(scale, 3, f"{what} mesh scale", "") if len(scale.split()) != 1 \
            else np.full(3, _floats(scale, 1, f"{what} mesh scale", "")[0])
        return CollisionGeometry("mesh", T, path=path, scale=s)
    if shape.tag == "box":
        size = _floats(shape.get("size"), 3, f"{what} box size", "")
        if np.any(size <= 0):
            raise RobotDescriptionError(f"{what}: box size must be positive: {size.tolist()}")
        return CollisionGeometry("box", T, size=size)
    radius = float(_floats(shape.get("radius"), 1, f"{what} {shape.tag} radius", "")[0])
    length = float(_floats(shape.get("length"), 1, f"{what} cylinder length", "")[0]) if shape.tag == "cylinder" else 0.0
    if radius <= 0 or (shape.tag == "cylinder" and length <= 0):
        raise RobotDescriptionError(f"{what}: {shape.tag} needs a positive radius (and length)")
    return CollisionGeometry(shape.tag, T, radius=radius, length=length)


def _joint(elem: ET.Element, links: dict[str, Link]) -> Joint:
    name = elem.get("name") or ""
    kind = elem.get("type") or ""
    what = f"joint {name!r}"
    if kind not in JOINT_TYPES:
        raise RobotDescriptionError(f"{what}: type {kind!r} is none of {JOINT_TYPES}")
    parent, child = elem.find("parent"), elem.find("child")
    p = parent.get("link") if parent is not None else None
    c = child.get("link") if child is not None else None
    for role, ln in (("parent", p), ("child", c)):
        if ln not in links:
            raise RobotDescriptionError(f"{what}: {role} link {ln!r} is not a link of the description")
    axis_elem = elem.find("axis")
    axis = _floats(axis_elem.get("xyz") if axis_elem is not None else None, 3, f"{what} axis", "1 0 0")
    if kind != "fixed":
        norm = float(np.linalg.norm(axis))
        if norm < AXIS_NORM_MIN:
            raise RobotDescriptionError(f"{what}: zero axis")
        axis = axis / norm
    lim = elem.find("limit")
    lower = upper = effort = None
    if lim is not None:
        if lim.get("effort") is not None:
            effort = float(_floats(lim.get("effort"), 1, f"{what} limit effort", "")[0])
        if kind in ("revolute", "prismatic"):
            lower = float(_floats(lim.get("lower"), 1, f"{what} limit lower", "0")[0])
            upper = float(_floats(lim.get("upper"), 1, f"{what} limit upper", "0")[0])
    elif kind in ("revolute", "prismatic"):
        raise RobotDescriptionError(f"{what}: a {kind} joint needs <limit>")
    if lower is not None and upper is not None and lower > upper:
        raise RobotDescriptionError(f"{what}: lower limit {lower} above upper limit {upper}")
    mim = elem.find("mimic")
    mimic = None
    if mim is not None:
        mimic = Mimic(joint=mim.get("joint") or "", multiplier=float(mim.get("multiplier", "1")),
                      offset=float(mim.get("offset", "0")))
    return Joint(name=name, type=kind, parent=str(p), child=str(c), T_parent_joint=_origin(elem, what), axis=axis,
                 lower=lower, upper=upper, effort=effort, mimic=mimic)


def parse_urdf(text: str, source: Path, search: tuple[Path, ...] = ()) -> RobotDescription:
    """A ``RobotDescription`` of URDF ``text`` (read from ``source``: relative mesh paths are
    resolved from its folder, ``package://`` on ``search``)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotDescriptionError(f"{source.name}: not XML: {exc}") from None
    if root.tag != "robot":
        raise RobotDescriptionError(f"{source.name}: root element is <{root.tag}>, not <robot>")
    links: dict[str, Link] = {}
    for le in root.findall("link"):
        name = le.get("name") or ""
        if name in links:
            raise RobotDescriptionError(f"{source.name}: link {name!r} defined twice")
        colls = tuple(_geometry(c, name, source.parent, search) for c in le.findall("collision"))
        links[name] = Link(name=name, collisions=colls)
    if not links:
        raise RobotDescriptionError(f"{source.name}: no <link>")
    joints: dict[str, Joint] = {}
    for je in root.findall("joint"):
        j = _joint(je, links)
        if j.name in joints:
            raise RobotDescriptionError(f"{source.name}: joint {j.name!r} defined twice")
        joints[j.name] = j
    for j in joints.values():
        if j.mimic is not None and j.mimic.joint not in joints:
            raise RobotDescriptionError(f"{source.name}: joint {j.name!r} mimics {j.mimic.joint!r}, which is no joint")
    children = [j.child for j in joints.values()]
    dup = sorted({c for c in children if children.count(c) > 1})
    if dup:
        raise RobotDescriptionError(f"{source.name}: links with two parent joints (not a tree): {dup}")
    roots = sorted(set(links) - set(children))
    if len(roots) != 1:
        raise RobotDescriptionError(f"{source.name}: the links form {len(roots)} trees (roots {roots}), not one")
    return RobotDescription(name=root.get("name") or source.stem, links=links, joints=joints, root=roots[0],
                            source=source, urdf=text)


def resolve_description_path(spec: str, search: tuple[Path, ...]) -> Path:
    """The file a configured description path names: ``$(find pkg)/rest``, ``package://pkg/rest``,
    or a plain path. Raises RobotDescriptionError if it names no file."""
    text = spec.strip()
    try:
        if text.startswith("$(find "):
            name, _, rest = text[len("$(find "):].partition(")")
            path = find_ros_package(name.strip(), search) / rest.lstrip("/")
        elif text.startswith("package://"):
            name, _, rest = text[len("package://"):].partition("/")
            path = find_ros_package(name, search) / rest
        else:
            path = Path(text)
    except PackageNotFound as exc:
        raise RobotDescriptionError(f"robot description {spec!r}: {exc}") from None
    if not path.is_file():
        raise RobotDescriptionError(f"robot description {spec!r}: no such file {path}")
    return path


def read_robot_description(path: Path, search: tuple[Path, ...] = (), xacro_args: dict[str, str] | None = None
                           ) -> RobotDescription:
    """Read a ``.urdf`` or ``.xacro`` file (any name containing ``.xacro`` is expanded first)."""
    path = Path(path)
    if ".xacro" in path.name:
        text = expand_xacro(path, search, xacro_args)
    else:
        try:
            text = path.read_text()
        except OSError as exc:
            raise RobotDescriptionError(f"robot description {path}: {exc}") from None
    return parse_urdf(text, path, search)


def description_digest(desc: RobotDescription) -> str:
    """sha256 (hex) of what a description says, independent of where it lies: every link's
    collision geometry (kind, pose, sizes, each mesh file's bytes and scale) and every joint
    (type, parent, child, origin, axis, limits, mimic), in name order. Moving the packages to
    another folder keeps it; editing a mesh or a joint changes it."""
    def floats(a) -> list[float] | None:
        return None if a is None else np.round(np.asarray(a, dtype=np.float64), 12).ravel().tolist()

    links = {name: [{"kind": g.kind, "T": floats(g.T_link_geom), "size": floats(g.size), "scale": floats(g.scale),
                     "radius": g.radius, "length": g.length,
                     "mesh": files_sha256([g.path]) if g.path is not None else None} for g in link.collisions]
             for name, link in sorted(desc.links.items())}
    joints = {name: {"type": j.type, "parent": j.parent, "child": j.child, "T": floats(j.T_parent_joint),
                     "axis": floats(j.axis), "lower": j.lower, "upper": j.upper,
                     "mimic": None if j.mimic is None else [j.mimic.joint, j.mimic.multiplier, j.mimic.offset]}
              for name, j in sorted(desc.joints.items())}
    payload = json.dumps({"root": desc.root, "links": links, "joints": joints}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def gripper_identity(spec: RobotGripperSpec, environ: dict[str, str] | None = None) -> dict:
    """What a configured robot gripper *is*, for fingerprints: the spec's fields without the
    file's location (``urdf``, ``search_path``) plus ``description_digest`` of the expanded
    description (read each time: an edited file counts at once). Raises RobotDescriptionError
    when the description cannot be read."""
    search = package_search_path(spec.search_path, environ)
    desc = read_robot_description(resolve_description_path(spec.urdf, search), search, spec.xacro_args)
    out = spec.model_dump(mode="json", exclude={"urdf", "search_path"})
    out["description_sha256"] = description_digest(desc)
    return out
