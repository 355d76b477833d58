"""The geometric gripper model: box presets, robot descriptions (URDF, xacro), mimic joints,
the opening <-> joint solve, the moving TCP, and the specific errors of bad descriptions.

A self-made gripper (a mesh palm in a ROS package, two box fingers on prismatic joints, the
second a <mimic> of the first with an offset, so the hand is asymmetric) is always tested;
the PAL and Robotiq 2F-85 descriptions of ../shared/data/grippers only when present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from homegrasp.pipeline.io.furniture import resolve_uri
from homegrasp.pipeline.io.meshes import read_obj_pieces
from homegrasp.pipeline.io.robot_description import (
    RobotDescriptionError,
    parse_urdf,
    read_robot_description,
    resolve_description_path,
)
from homegrasp.pipeline.io.ros_packages import PackageNotFound, find_ros_package, package_search_path
from homegrasp.schemas.config import ConfigError, load_config
from homegrasp.schemas.gripper import (
    GRIPPER_PRESETS,
    ROBOT_GRIPPER_PRESETS,
    GripperSpec,
    RobotGripperSpec,
    gripper_from_config,
)
from homegrasp.stages.sim.gripper_collision import (
    Obstacle,
    box_gripper,
    convex_gripper,
    obstacle_from_hulls,
    pieces_collide,
    poses_collide,
)
from homegrasp.stages.sim.gripper_model import GripperModel, GripperModelError, box_corners
from homegrasp.stages.sim.gripper_sim import gripper_urdf

GRIPPERS = Path(__file__).resolve().parents[2] / "shared" / "data" / "grippers"
needs_shared = pytest.mark.skipif(not (GRIPPERS / "robotiq_2f85").is_dir() or not (GRIPPERS / "pal_gripper").is_dir(),
                                  reason="gripper descriptions (../shared/data/grippers) not present")
NO_ENV: dict[str, str] = {}  # no ROS_PACKAGE_PATH: every test names its search path

FINGER = """
  <link name="{name}"><collision><origin xyz="{cx} 0 0.025"/><geometry><box size="0.01 0.02 0.05"/></geometry>
  </collision></link>
  <joint name="{name}_joint" type="prismatic"><parent link="palm"/><child link="{name}"/>
    <origin xyz="0 0 0.03"/><axis xyz="{axis}"/><limit lower="0" upper="{upper}" effort="10" velocity="0.1"/>{mimic}
  </joint>"""


def toy_package(root: Path, *, axis_a: str = "-1 0 0", axis_b: str = "1 0 0", palm_mesh: str = "palm.stl",
                mimic: str = '<mimic joint="finger_a_joint" multiplier="1" offset="0.002"/>', upper: float = 0.04,
                finger_b: str | None = None) -> Path:
    """A ROS package ``toy_gripper_description`` (folder ``toy/``) with urdf/toy.urdf: a 6 x 3 x 3 cm
    mesh palm (package:// URI), finger_a (inner face at x = -q) and finger_b (x = q + 2 mm, a mimic);
    both limited to [0, upper]."""
    pkg = root / "toy"
    (pkg / "meshes").mkdir(parents=True, exist_ok=True)
    (pkg / "urdf").mkdir(exist_ok=True)
    (pkg / "package.xml").write_text("<package format='3'><name>toy_gripper_description</name></package>")
    palm = trimesh.creation.box((0.06, 0.03, 0.03))
    palm.apply_translation((0.0, 0.0, 0.015))
    palm.export(pkg / "meshes" / "palm.stl")
    fingers = (FINGER.format(name="finger_a", cx=-0.005, axis=axis_a, upper=upper, mimic="")
               + (finger_b or FINGER.format(name="finger_b", cx=0.005, axis=axis_b, upper=upper, mimic=mimic)))
    (pkg / "urdf" / "toy.urdf").write_text(
        f"""<?xml version="1.0"?><robot name="toy">
  <link name="palm"><collision><geometry>
    <mesh filename="package://toy_gripper_description/meshes/{palm_mesh}"/></geometry></collision></link>
  {fingers}
</robot>""")
    return pkg


def toy_spec(root: Path, **kw) -> RobotGripperSpec:
    fields = dict(name="toy", urdf="$(find toy_gripper_description)/urdf/toy.urdf", search_path=(str(root),),
                  pad_links=("finger_a", "finger_b"), opening_joints=("finger_a_joint",))
    return RobotGripperSpec(**{**fields, **kw})


def toy_model(tmp_path: Path, spec_kw: dict | None = None, **pkg_kw) -> GripperModel:
    toy_package(tmp_path, **pkg_kw)
    return GripperModel.from_description(toy_spec(tmp_path, **(spec_kw or {})), cache_dir=tmp_path / "cache",
                                         environ=NO_ENV)


# ---------------------------------------------------------------- box presets


@pytest.mark.parametrize("preset", sorted(GRIPPER_PRESETS))
def test_box_presets_give_their_boxes_vertex_for_vertex(preset):
    spec = GRIPPER_PRESETS[preset]
    model = GripperModel.from_spec(spec)
    assert model.max_opening_m == spec.max_opening_m and model.min_opening_m == 0.0
    for w in (None, 0.0, 0.0123, 0.5 * spec.max_opening_m, spec.max_opening_m):
        got = model.pieces(w)
        want = [box_corners(b.size, b.center) for b in spec.boxes(w)]
        assert len(got) == 3 and all(np.array_equal(g, e) for g, e in zip(got, want))
    # the kinematic path of the same model agrees: q = w / 2, TCP from the pads = the spec's TCP
    assert model.driving_value(0.05) == pytest.approx(0.025, abs=1e-9)
    assert model.joint_positions(0.05) == pytest.approx({"finger_1_joint": 0.025, "finger_2_joint": 0.025}, abs=1e-9)
    fk = model.link_poses(0.025)
    for piece, box in zip(model.pieces_local, spec.boxes(0.05)):
        assert np.allclose(piece.vertices @ fk[piece.link][:3, :3].T + fk[piece.link][:3, 3], box_corners(box.size, box.center), atol=1e-12)
    pads_rule = GripperModel(spec.name, model.description, model.pieces_local, model.pad_links, model.opening_joints,
                             (1, 0, 0), (0, 0, 1), tcp_from_tip_m=spec.tip_beyond_tcp_m)
    for w in (0.0, 0.03, spec.max_opening_m):
        assert np.allclose(pads_rule.T_base_tcp(w), np.eye(4), atol=1e-12)
    bounds, _ = pads_rule.contact_patches(spec.max_opening_m)
    assert np.allclose(bounds[0], [[-0.5 * spec.max_opening_m, -0.5 * spec.finger_width_m, spec.pad_z_min],
                                   [-0.5 * spec.max_opening_m, 0.5 * spec.finger_width_m, spec.pad_z_max]])
    with pytest.raises(GripperModelError, match="outside the limits"):
        model.pieces(spec.max_opening_m + 0.001)
    assert model.driving_effort(spec.max_force_n, 0.04) == pytest.approx(spec.max_force_n)  # GripperBody's motors


def test_the_pybullet_gripper_urdf_is_the_same_hand(tmp_path):
    """The URDF the grasp trial loads (stages.sim.gripper_sim.gripper_urdf) read as a robot
    description: its joints close the pads (q = closing travel) and its pieces are the spec's boxes."""
    spec = GRIPPER_PRESETS["pal"]
    desc = parse_urdf(gripper_urdf(spec), tmp_path / "gripper.urdf")
    rspec = RobotGripperSpec(name="pal-sim", urdf="gripper.urdf", pad_links=("finger_0", "finger_1"),
                             opening_joints=("finger_joint_0", "finger_joint_1"), tcp_from_tip_m=spec.tip_beyond_tcp_m)
    model = GripperModel.from_parsed(rspec, desc, cache_dir=tmp_path)
    assert model.max_opening_m == pytest.approx(spec.max_opening_m, abs=1e-6)
    for w in (0.0, 0.031, spec.max_opening_m):
        assert model.driving_value(w) == pytest.approx(0.5 * (spec.max_opening_m - w), abs=1e-6)  # GripperBody.teleport
        for got, box in zip(model.pieces(w), spec.boxes(w)):
            assert np.allclose(np.sort(got, axis=0), np.sort(box_corners(box.size, box.center), axis=0), atol=2e-6)


# ---------------------------------------------------------------- a self-made description


def test_self_made_gripper_follows_its_mimic_joint(tmp_path):
    model = toy_model(tmp_path)
    # finger_b's limit (0.04) stops the driving joint at 0.038: its mimic offset is 2 mm
    assert model.base_link == "palm" and model.q_lower == 0.0 and model.q_upper == pytest.approx(0.038)
    assert model.min_opening_m == pytest.approx(0.002) and model.max_opening_m == pytest.approx(0.078)
    q = model.driving_value(0.05)
    assert q == pytest.approx(0.024, abs=1e-8) and model.opening_at(q) == pytest.approx(0.05, abs=1e-8)
    assert model.joint_positions(0.05) == pytest.approx({"finger_a_joint": 0.024, "finger_b_joint": 0.026}, abs=1e-8)
    # TCP midway between the inner faces (x = -q and q + 2 mm), at the middle of the pads along z
    T = model.T_base_tcp(0.05)
    assert np.allclose(T[:3, :3], np.eye(3)) and np.allclose(T[:3, 3], [0.001, 0.0, 0.055], atol=1e-8)
    assert model.tcp_depth_m(0.01) == pytest.approx(0.0, abs=1e-12)
    assert model.driving_effort(5.0, 0.05) == pytest.approx(10.0)  # one motor moves both pads
    pieces = dict(zip(model.piece_links, model.pieces(0.05)))
    assert set(pieces) == {"palm", "finger_a", "finger_b"}
    a, b = pieces["finger_a"], pieces["finger_b"]
    assert a[:, 0].max() == pytest.approx(-0.025, abs=1e-8) and b[:, 0].min() == pytest.approx(0.025, abs=1e-8)
    assert a[:, 2].min() == pytest.approx(-0.025) and a[:, 2].max() == pytest.approx(0.025)
    # the palm mesh (package://, a convex STL) is its hull: 8 corners, its front face 2.5 cm behind the TCP
    palm = pieces["palm"]
    assert len(palm) == 8 and palm[:, 2].max() == pytest.approx(0.03 - 0.055)
    assert np.ptp(palm, axis=0) == pytest.approx([0.06, 0.03, 0.03])
    # the hand at one opening in the TCP frame of another: the TCP does not move, the pads do
    open_at_w = dict(zip(model.piece_links, model.pieces(model.max_opening_m, frame_opening_m=0.05)))
    assert open_at_w["finger_b"][:, 0].min() == pytest.approx(0.039, abs=1e-8)
    bounds, centres = model.contact_patches(0.05)
    assert np.allclose(centres, [[-0.025, 0, 0], [0.025, 0, 0]], atol=1e-8)
    assert np.allclose(bounds[1], [[0.025, -0.01, -0.025], [0.025, 0.01, 0.025]], atol=1e-8)


def test_tcp_from_tip_and_a_cap_on_the_opening(tmp_path):
    model = toy_model(tmp_path, spec_kw={"tcp_from_tip_m": 0.01, "max_opening_m": 0.06})
    assert model.T_base_tcp(0.03)[2, 3] == pytest.approx(0.08 - 0.01)
    assert model.max_opening_m == 0.06 and model.mechanical_max_opening_m == pytest.approx(0.078)
    with pytest.raises(GripperModelError, match=r"opening 0\.070000 m is outside the limits \[0\.002000, 0\.060000\]"):
        model.driving_value(0.07)
    with pytest.raises(GripperModelError, match="outside the limits"):
        model.pieces(0.001)


def test_xacro_with_find_include_and_args(tmp_path):
    pkg = toy_package(tmp_path)
    (pkg / "urdf" / "finger.xacro").write_text("""<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="finger" params="name sign stroke mimic:=''">
    <link name="${name}"><collision><origin xyz="${sign * 0.005} 0 0.025"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry></collision></link>
    <joint name="${name}_joint" type="prismatic"><parent link="palm"/><child link="${name}"/>
      <origin xyz="0 0 0.03"/><axis xyz="${sign} 0 0"/><limit lower="0" upper="${stroke}" effort="1" velocity="1"/>
      <xacro:if value="${mimic != ''}"><mimic joint="${mimic}"/></xacro:if>
    </joint>
  </xacro:macro>
</robot>""")
    (pkg / "urdf" / "toy.urdf.xacro").write_text("""<?xml version="1.0"?>
<robot name="toy" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="stroke" default="0.04"/>
  <xacro:include filename="$(find toy_gripper_description)/urdf/finger.xacro"/>
  <link name="palm"><collision><geometry>
    <mesh filename="package://toy_gripper_description/meshes/palm.stl"/></geometry></collision></link>
  <xacro:finger name="finger_a" sign="-1" stroke="$(arg stroke)"/>
  <xacro:finger name="finger_b" sign="1" stroke="$(arg stroke)" mimic="finger_a_joint"/>
</robot>""")
    spec = toy_spec(tmp_path, urdf="package://toy_gripper_description/urdf/toy.urdf.xacro", xacro_args={"stroke": "0.03"})
    model = GripperModel.from_description(spec, cache_dir=tmp_path / "cache", environ=NO_ENV)
    assert model.q_upper == pytest.approx(0.03) and model.max_opening_m == pytest.approx(0.06)
    assert model.description.joints["finger_b_joint"].mimic is not None
    default = GripperModel.from_description(spec.model_copy(update={"xacro_args": {}}), cache_dir=tmp_path, environ=NO_ENV)
    assert default.max_opening_m == pytest.approx(0.08)
    # a package that is on no folder of the search path
    (pkg / "urdf" / "toy.urdf.xacro").write_text((pkg / "urdf" / "toy.urdf.xacro").read_text()
                                                 .replace("$(find toy_gripper_description)", "$(find no_such_pkg)"))
    with pytest.raises(RobotDescriptionError, match="ROS package 'no_such_pkg' not found"):
        GripperModel.from_description(spec, cache_dir=tmp_path, environ=NO_ENV)


def test_ros_package_search(tmp_path):
    toy_package(tmp_path / "ws" / "src")
    search = package_search_path((str(tmp_path / "elsewhere"),), {"ROS_PACKAGE_PATH": str(tmp_path / "ws")})
    assert search[0] == tmp_path / "elsewhere" and search[1] == tmp_path / "ws"
    assert find_ros_package("toy_gripper_description", search) == (tmp_path / "ws" / "src" / "toy").resolve()
    assert find_ros_package("pal_urdf_utils", search).name == "pal_urdf_utils"  # the bundled stand-in, last
    with pytest.raises(PackageNotFound, match="'toy_other' not found"):
        find_ros_package("toy_other", search)
    with pytest.raises(RobotDescriptionError, match="no such file"):
        resolve_description_path("$(find toy_gripper_description)/urdf/nope.urdf", search)
    # the furniture reader's URI resolver answers package:// the same way (SDF meshes in ROS packages)
    uri = "package://toy_gripper_description/meshes/palm.stl"
    assert resolve_uri(uri, tmp_path, (tmp_path / "ws",)) == (tmp_path / "ws" / "src" / "toy" / "meshes" / "palm.stl").resolve()
    with pytest.raises(FileNotFoundError, match="no file"):
        resolve_uri(uri.replace("palm", "gone"), tmp_path, (tmp_path / "ws",))


@pytest.mark.slow
def test_concave_collision_mesh_is_decomposed_and_cached(tmp_path):
    """A U-shaped palm (concave): CoACD pieces, cached by content; a second model reads the cache."""
    pkg = toy_package(tmp_path)
    parts = [trimesh.creation.box((0.06, 0.03, 0.01)), trimesh.creation.box((0.01, 0.03, 0.03)),
             trimesh.creation.box((0.01, 0.03, 0.03))]
    for p, t in zip(parts, ((0, 0, 0.005), (-0.025, 0, 0.015), (0.025, 0, 0.015))):
        p.apply_translation(t)
    u = trimesh.boolean.union(parts, engine="manifold")
    assert u.is_watertight and u.volume < 0.8 * u.convex_hull.volume
    u.export(pkg / "meshes" / "palm_u.stl")
    (pkg / "urdf" / "toy.urdf").write_text((pkg / "urdf" / "toy.urdf").read_text().replace("palm.stl", "palm_u.stl"))
    counts: dict[str, float] = {}

    def count(name: str, n: float) -> None:
        counts[name] = counts.get(name, 0) + n

    spec = toy_spec(tmp_path)
    model = GripperModel.from_description(spec, cache_dir=tmp_path / "cache", environ=NO_ENV, count=count)
    palm = [v for ln, v in zip(model.piece_links, model.pieces(0.05)) if ln == "palm"]
    assert len(palm) >= 2 and counts == {"coacd_decompositions": 1}
    # no piece fills the notch between the uprights (x in (-0.02, 0.02), z > 1 cm above the base)
    notch = np.array([0.0, 0.0, 0.02 - 0.055])  # a point in the notch, TCP frame
    assert all(not (np.all(notch > v.min(axis=0)) and np.all(notch < v.max(axis=0))) for v in palm)
    again = GripperModel.from_description(spec, cache_dir=tmp_path / "cache", environ=NO_ENV, count=count)
    assert counts == {"coacd_decompositions": 1, "coacd_cache_hits": 1}
    assert all(np.array_equal(a, b) for a, b in zip(again.pieces(0.05), model.pieces(0.05)))


# ---------------------------------------------------------------- specific errors


def test_no_such_link_or_joint(tmp_path):
    toy_package(tmp_path)
    with pytest.raises(GripperModelError, match="no such link 'finger_c'"):
        GripperModel.from_description(toy_spec(tmp_path, pad_links=("finger_a", "finger_c")), cache_dir=tmp_path,
                                      environ=NO_ENV)
    with pytest.raises(GripperModelError, match="no such joint 'finger_joint'"):
        GripperModel.from_description(toy_spec(tmp_path, opening_joints=("finger_joint",)), cache_dir=tmp_path,
                                      environ=NO_ENV)
    with pytest.raises(GripperModelError, match="mimics 'finger_a_joint'; name the joint it follows"):
        GripperModel.from_description(toy_spec(tmp_path, opening_joints=("finger_b_joint",)), cache_dir=tmp_path,
                                      environ=NO_ENV)
    with pytest.raises(GripperModelError, match="base link 'finger_a' moves with the opening"):
        GripperModel.from_description(toy_spec(tmp_path, base_link="finger_a"), cache_dir=tmp_path, environ=NO_ENV)


def test_joints_that_do_not_close_the_jaws(tmp_path):
    with pytest.raises(GripperModelError, match="do not close the jaws"):
        toy_model(tmp_path, axis_a="0 1 0", axis_b="0 1 0")  # the fingers slide sideways


def test_opening_that_is_not_monotonic(tmp_path):
    # finger_b swings on a hinge (about y) through theta = 50 q - 1 in [-1, 1] rad: its pad, 3 cm out
    # on the arm, comes closest at theta = 0 and recedes again, so the gap shrinks, then grows
    swing = """
  <link name="finger_b"><collision><origin xyz="0.03 0 0"/><geometry><box size="0.01 0.02 0.05"/></geometry>
  </collision></link>
  <joint name="finger_b_joint" type="revolute"><parent link="palm"/><child link="finger_b"/>
    <origin xyz="0 0 0.06"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="finger_a_joint" multiplier="50" offset="-1"/></joint>"""
    with pytest.raises(GripperModelError, match="not monotonic"):
        toy_model(tmp_path, finger_b=swing)


def test_collision_mesh_missing(tmp_path):
    with pytest.raises(RobotDescriptionError, match="link 'palm' collision: collision mesh missing"):
        toy_model(tmp_path, palm_mesh="gone.stl")


def test_closing_and_approach_axes_inconsistent_with_the_pads(tmp_path):
    with pytest.raises(GripperModelError, match="reverse closing_axis or swap pad_links"):
        toy_model(tmp_path, spec_kw={"closing_axis": (-1.0, 0.0, 0.0)})
    with pytest.raises(GripperModelError, match=r"closing_axis is inconsistent with the pads: from 'finger_a' to 'finger_b' is .* deg off"):
        toy_model(tmp_path, spec_kw={"closing_axis": (1.0, 1.0, 0.0)})
    with pytest.raises(GripperModelError, match="approach_axis is inconsistent with the pads"):
        toy_model(tmp_path, spec_kw={"approach_axis": (0.0, 0.0, -1.0)})
    with pytest.raises(ValueError, match="perpendicular"):
        toy_spec(tmp_path, approach_axis=(1.0, 0.0, 0.0))


def test_malformed_descriptions(tmp_path):
    bad = {
        "not XML": "<robot",
        "no <link>": "<robot name='x'/>",
        "parent link 'nope' is not a link": "<robot><link name='a'/><joint name='j' type='fixed'><parent link='nope'/>"
                                            "<child link='a'/></joint></robot>",
        "a prismatic joint needs <limit>": "<robot><link name='a'/><link name='b'/><joint name='j' type='prismatic'>"
                                           "<parent link='a'/><child link='b'/></joint></robot>",
        "type 'floating' is none of": "<robot><link name='a'/><link name='b'/><joint name='j' type='floating'>"
                                      "<parent link='a'/><child link='b'/></joint></robot>",
        "mimics 'k', which is no joint": "<robot><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
                                         "<parent link='a'/><child link='b'/><limit lower='0' upper='1'/>"
                                         "<mimic joint='k'/></joint></robot>",
        "form 2 trees": "<robot><link name='a'/><link name='b'/></robot>",
        "geometry 'capsule' is none of": "<robot><link name='a'><collision><geometry><capsule/></geometry>"
                                         "</collision></link></robot>",
    }
    for message, text in bad.items():
        with pytest.raises(RobotDescriptionError, match=message):
            parse_urdf(text, tmp_path / "bad.urdf")
    (tmp_path / "bad.urdf.xacro").write_text("<robot xmlns:xacro='http://www.ros.org/wiki/xacro'>"
                                             "<xacro:include filename='missing.xacro'/></robot>")
    with pytest.raises(RobotDescriptionError, match="xacro could not expand bad.urdf.xacro"):
        read_robot_description(tmp_path / "bad.urdf.xacro")


# ---------------------------------------------------------------- configuration


def test_gripper_config_values():
    assert gripper_from_config("pal") is GRIPPER_PRESETS["pal"]
    assert gripper_from_config("robotiq-2f85") is ROBOT_GRIPPER_PRESETS["robotiq-2f85"]
    moved = gripper_from_config({"preset": "robotiq-2f85", "search_path": ["/opt/descriptions"]})
    assert isinstance(moved, RobotGripperSpec) and moved.search_path == ("/opt/descriptions",)
    assert isinstance(gripper_from_config({"name": "g", "urdf": "g.urdf", "pad_links": ["a", "b"], "opening_joints": ["j"]}),
                      RobotGripperSpec)
    assert isinstance(gripper_from_config(GRIPPER_PRESETS["franka"].model_dump()), GripperSpec)
    with pytest.raises(ValueError, match="unknown gripper preset 'robotiq'"):
        gripper_from_config("robotiq")
    # a run's configuration takes every kind
    assert load_config("default", overrides={"gripper": "robotiq-2f85"}).gripper == ROBOT_GRIPPER_PRESETS["robotiq-2f85"]
    assert load_config("default").gripper == GRIPPER_PRESETS["pal"]
    with pytest.raises(ConfigError, match="unknown gripper preset 'robotiq'"):
        load_config("default", overrides={"gripper": "robotiq"})


def test_fingerprint_follows_the_description_not_its_folder(tmp_path):
    """The stage fingerprint of a robot gripper hashes what the description says: the same
    package in another folder gives the same fingerprint, an edited joint limit another."""
    from homegrasp.pipeline.engine import stage_fingerprint
    from homegrasp.stages.objects.grasp_sampling import STAGE

    a, b = tmp_path / "a", tmp_path / "b"
    for root in (a, b):
        root.mkdir()
        toy_package(root)
    fp = [stage_fingerprint(STAGE, load_config("tiny", overrides={"gripper": toy_spec(root).model_dump()}))
          for root in (a, b)]
    assert fp[0] == fp[1]
    urdf = b / "toy" / "urdf" / "toy.urdf"
    urdf.write_text(urdf.read_text().replace('upper="0.04"', 'upper="0.039"', 1))
    edited = stage_fingerprint(STAGE, load_config("tiny", overrides={"gripper": toy_spec(b).model_dump()}))
    assert edited != fp[0]
    box = stage_fingerprint(STAGE, load_config("tiny"))
    assert box not in fp


# ---------------------------------------------------------------- real descriptions


@needs_shared
def test_pal_urdf_matches_the_pal_box_preset():
    box = GRIPPER_PRESETS["pal"]
    spec = ROBOT_GRIPPER_PRESETS["pal-urdf"].model_copy(update={"search_path": (str(GRIPPERS),)})
    model = GripperModel.from_description(spec, environ=NO_ENV)
    # two independent prismatic fingers of 0.045 m: the URDF opens 9 cm, the box preset uses 8
    assert model.mechanical_max_opening_m == pytest.approx(0.09, abs=1e-5)
    assert model.tcp_depth_m(0.02) == pytest.approx(0.0, abs=1e-9)
    bounds, _ = model.contact_patches(box.max_opening_m)
    for side, sign in ((0, -1), (1, 1)):
        lo, hi = bounds[side]
        assert lo[0] == pytest.approx(sign * 0.04, abs=1e-4)
        assert hi[1] - lo[1] == pytest.approx(box.finger_width_m, abs=1e-4)
        assert lo[2] == pytest.approx(box.pad_z_min, abs=1e-4) and hi[2] == pytest.approx(box.pad_z_max, abs=1e-4)
    pieces = dict(zip(model.piece_links, model.pieces(box.max_opening_m)))
    for pad, want in zip(model.pad_links, spec_boxes := box.finger_boxes(box.max_opening_m)):
        assert np.allclose(np.sort(pieces[pad], axis=0), np.sort(box_corners(want.size, want.center), axis=0), atol=2e-4)
    assert len(spec_boxes) == 2
    palm = pieces["gripper_link"]
    # the real palm is a rounded 10.3 x 7.8 cm hull whose face is 11.2 cm behind the TCP (box: 11 x 6, 12 cm)
    assert palm[:, 2].max() == pytest.approx(-box.tcp_offset_m, abs=0.01)
    assert np.ptp(palm[:, 0]) == pytest.approx(box.palm_size_m[0], abs=0.01)


@needs_shared
def test_robotiq_2f85_opening_and_curling_tips():
    spec = ROBOT_GRIPPER_PRESETS["robotiq-2f85"].model_copy(update={"search_path": (str(GRIPPERS),)})
    model = GripperModel.from_description(spec, environ=NO_ENV)
    assert model.max_opening_m == pytest.approx(0.085, abs=5e-4) and model.min_opening_m < 1e-3
    assert model.driving_value(model.max_opening_m) == pytest.approx(0.0, abs=1e-6)      # knuckle at 0: open
    assert model.driving_value(model.min_opening_m) == pytest.approx(0.8, abs=1e-6)      # 0.8 rad: closed
    js = model.joint_positions(0.04)
    q = js["robotiq_85_left_knuckle_joint"]
    assert js["robotiq_85_right_knuckle_joint"] == pytest.approx(-q) and js["robotiq_85_left_inner_knuckle_joint"] == q
    assert js["robotiq_85_left_finger_tip_joint"] == pytest.approx(-q) and js["robotiq_85_right_finger_tip_joint"] == q
    # the linkage carries the tips (and so the TCP between them) forward as the hand closes
    # (measured: 4.0 mm at 7.5 cm, 11.5 mm at 4.2 cm, 13.7 mm at most near 1 cm, 13.5 mm shut)
    depths = np.array([model.tcp_depth_m(w) for w in np.linspace(model.max_opening_m, model.min_opening_m, 9)])
    assert depths[0] == 0.0 and np.all(np.diff(depths[:7]) > 0.0)
    assert depths.max() == pytest.approx(0.0137, abs=5e-4) and depths[-1] == pytest.approx(0.0135, abs=5e-4)
    # 5 N at the pads is a knuckle torque of 5 N x |dw/dq| (measured: 0.43 N m open, 0.55 at 4 cm)
    rates = [model.opening_rate(w) for w in (0.085, 0.04, 0.01)]
    assert rates == pytest.approx([0.0868, 0.1105, 0.1143], abs=5e-4)
    assert model.driving_effort(5.0, 0.04) == pytest.approx(5.0 * rates[1])
    assert model.driving_value(0.085) == model.driving_value(model.max_opening_m)  # 0.085 on a 0.08499999 m hand
    # in the frame of the open hand's TCP the fingertip pieces move forward along z while closing
    tips = [i for i, ln in enumerate(model.piece_links) if ln in model.pad_links]
    z_open = [model.pieces(model.max_opening_m)[i][:, 2].max() for i in tips]
    z_closed = [model.pieces(0.02, frame_opening_m=model.max_opening_m)[i][:, 2].max() for i in tips]
    assert all(c - o > 0.01 for o, c in zip(z_open, z_closed))
    # the four-bar keeps the pads parallel: the contact patches stay ~2.2 x 3.8 cm and face each other
    for w in (0.01, 0.05, 0.08):
        bounds, centres = model.contact_patches(w)
        assert centres[1, 0] - centres[0, 0] == pytest.approx(w, abs=1e-6)
        assert np.allclose(centres[:, 2], 0.0, atol=1e-6)
        assert np.ptp(bounds[:, :, 2], axis=1) == pytest.approx([0.038, 0.038], abs=2e-3)


# ---------------------------------------------------------------- fcl collision with the pieces


def _duck() -> Obstacle:
    """pybullet's duck as its 5 V-HACD hulls (concave overall, ~8 x 8 x 6 cm), in its own frame."""
    import pybullet_data

    pieces = read_obj_pieces(Path(pybullet_data.getDataPath()) / "duck_vhacd.obj")
    assert pieces is not None
    return obstacle_from_hulls([0.05 * p for p in pieces])


def _random_poses(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-spread, spread, (n, 3))
    return T


@pytest.mark.parametrize("preset", sorted(GRIPPER_PRESETS))
def test_convex_pieces_collide_like_the_boxes(preset):
    """The box presets' pieces through the convex-piece path give the box path's answers on a
    concave object, pose for pose (random TCP poses about the duck, several openings)."""
    spec = GRIPPER_PRESETS[preset]
    model, boxes, duck = GripperModel.from_spec(spec), box_gripper(spec), _duck()
    rng = np.random.default_rng(23)
    for w in (spec.max_opening_m, 0.5 * spec.max_opening_m, 0.01):
        T = _random_poses(rng, 600, 0.12)
        want = poses_collide(boxes, T, w, duck)
        got = pieces_collide(convex_gripper(model.pieces(w), w), T, duck)
        assert 0.1 < want.mean() < 0.9 and np.array_equal(got, want)


@needs_shared
def test_robotiq_pieces_in_collision():
    """The open Robotiq clears a 6 cm cube centred between its pads; closed to 5 cm its pads
    are inside it; and with the TCP 5 cm past the cube centre the base (4 cm behind the TCP) hits."""
    spec = ROBOT_GRIPPER_PRESETS["robotiq-2f85"].model_copy(update={"search_path": (str(GRIPPERS),)})
    model = GripperModel.from_description(spec, environ=NO_ENV)
    cube = obstacle_from_hulls([trimesh.creation.box((0.06, 0.06, 0.06)).vertices])
    at = np.eye(4)[None]
    deep = np.eye(4)[None].copy()
    deep[0, 2, 3] = 0.05
    w = model.max_opening_m
    assert pieces_collide(convex_gripper(model.pieces(w), w), np.concatenate([at, deep]), cube).tolist() == [False, True]
    assert pieces_collide(convex_gripper(model.pieces(0.05), 0.05), at, cube).tolist() == [True]


# ---------------------------------------------------------------- forward kinematics vs. pybullet


def _pybullet_frames(desc, values: dict[str, float], search: tuple[Path, ...], tmp: Path) -> dict[str, np.ndarray]:
    """{link: T_root_link} pybullet computes for the description with the joints at ``values``
    (pybullet ignores <mimic>: every joint is set explicitly)."""
    import re

    import pybullet

    text = re.sub(r'filename="package://([^/"]+)/', lambda m: f'filename="{find_ros_package(m.group(1), search)}/',
                  desc.urdf)
    path = tmp / "robot.urdf"
    path.write_text(text)
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
        frames = {desc.root: np.eye(4)}
        for i in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            info = pybullet.getJointInfo(body, i, physicsClientId=cid)
            pybullet.resetJointState(body, i, values.get(info[1].decode(), 0.0), physicsClientId=cid)
        for i in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            link = pybullet.getJointInfo(body, i, physicsClientId=cid)[12].decode()
            state = pybullet.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
            T = np.eye(4)
            T[:3, :3] = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            T[:3, 3] = state[4]
            frames[link] = T
        return frames
    finally:
        pybullet.disconnect(cid)


def _check_fk_against_pybullet(model: GripperModel, search: tuple[Path, ...], tmp: Path) -> float:
    worst = 0.0
    for w in np.linspace(model.min_opening_m, model.max_opening_m, 4):
        q = model.driving_value(w)
        ours = model.link_poses(q)
        theirs = _pybullet_frames(model.description, model.joint_values(q), search, tmp)
        T_root_base = theirs[model.base_link]
        for link, T in theirs.items():
            diff = np.abs(np.linalg.inv(T_root_base) @ T - ours[link]).max()
            worst = max(worst, float(diff))
    return worst


def test_forward_kinematics_agrees_with_pybullet(tmp_path):
    model = toy_model(tmp_path)
    assert _check_fk_against_pybullet(model, (tmp_path,), tmp_path) < 1e-6


@needs_shared
@pytest.mark.parametrize("preset", ["pal-urdf", "robotiq-2f85"])
def test_real_descriptions_forward_kinematics_agrees_with_pybullet(preset, tmp_path):
    """Every link frame of the PAL and Robotiq descriptions at four openings, mimic joints set
    from the model, against pybullet's forward kinematics of the same expanded URDF."""
    spec = ROBOT_GRIPPER_PRESETS[preset].model_copy(update={"search_path": (str(GRIPPERS),)})
    model = GripperModel.from_description(spec, environ=NO_ENV)
    assert _check_fk_against_pybullet(model, package_search_path(spec.search_path, NO_ENV), tmp_path) < 1e-6
