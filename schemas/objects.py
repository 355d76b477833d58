"""Object sets and prepared-object records (SPEC §2), plus the grasp-table layout.

- ``ObjectSetManifest``: a YAML manifest describing one object set (source, scale,
  mass, categories, split). Paths in it are relative to the manifest file and must
  stay inside the manifest's directory (``root``).
- ``ObjectRecord``: what ``objects.prepare`` writes per object (``record.json``).
  Object frame: origin at the centre of mass of the prepared (cleaned, scaled) mesh,
  axes those of the source mesh. Units: m, kg, kg·m².
- ``GRASP_TABLE_LAYOUT``: the ``grasps`` group written by ``objects.grasps``.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .layout import ArraySpec, GroupSpec
from .tolerances import UNIT_SUM_ATOL

# The object record's repair notes (``ObjectRecord.notes``): a note starting with
# REPAIR_PREFIX says the mesh was changed to make it a valid solid; older datasets wrote
# "filled holes" / "dropped ... faces" notes.
REPAIR_PREFIX = "repaired: "
_OLD_REPAIR_NOTES = ("filled holes", "dropped ")


def is_repair_note(note: str) -> bool:
    """True for a note that says the mesh was changed to make it a valid solid."""
    return note.startswith(REPAIR_PREFIX) or note.startswith(_OLD_REPAIR_NOTES)

OBJECT_ID_PATTERN = re.compile(r"^[A-Za-z0-9._-]+$")


def sanitise_name(text: str) -> str:
    """Map any text to [A-Za-z0-9._-] (other characters become '_')."""
    out = re.sub(r"[^A-Za-z0-9._-]", "_", text).strip("_")
    return out or "_"


def object_id(set_name: str, name: str) -> str:
    """The object id ``<set>--<name>``, sanitised to [A-Za-z0-9._-]."""
    return f"{sanitise_name(set_name)}--{sanitise_name(name)}"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------- manifest: source
class DirSource(_Model):
    """Mesh (or URDF) files matching ``glob`` under ``dir`` (relative to the manifest)."""

    kind: Literal["dir"] = "dir"
    dir: str = "."
    glob: str = Field(description="e.g. '*/google_16k/textured.obj' or '**/*.urdf'.")
    name_from: Literal["stem", "parent", "relative"] = Field(
        "relative", description="Object name: file stem, parent directory name, or the relative path.")


class FilesSource(_Model):
    """An explicit list of files (relative to the manifest); names are the file stems
    unless given as ``{name: path}``."""

    kind: Literal["files"] = "files"
    files: tuple[str, ...] | dict[str, str]


class PybulletDataSource(_Model):
    """Files inside the installed ``pybullet_data`` package, resolved at run time from
    ``pybullet_data.getDataPath()`` (never an absolute path in a manifest)."""

    kind: Literal["pybullet_data"] = "pybullet_data"
    files: dict[str, str] | None = Field(None, description="name -> relative path (URDF or mesh).")
    glob: str | None = Field(None, description="relative glob, e.g. 'random_urdfs/*/*.urdf'.")
    name_from: Literal["stem", "parent", "relative"] = "stem"

    @model_validator(mode="after")
    def _one_of(self) -> PybulletDataSource:
        if (self.files is None) == (self.glob is None):
            raise ValueError("give exactly one of 'files' or 'glob'")
        return self


class BuiltinSource(_Model):
    """Shapes made by a built-in generator (``stages/objects/procedural_objects.py``)."""

    kind: Literal["builtin"] = "builtin"
    generator: Literal["procedural-household", "blocks"]
    count: int = Field(ge=1, description="Number of objects the generator makes.")


Source = Annotated[DirSource | FilesSource | PybulletDataSource | BuiltinSource, Field(discriminator="kind")]


# ---------------------------------------------------------------- manifest: rules
class ScaleRule(_Model):
    """How a source mesh becomes metric (SPEC §2 step 2).

    keep:                  already in metres (YCB, BigBIRD).
    factor:                multiply by ``factors[name]`` if listed, else ``factor`` (e.g. 0.001 for mm).
    revert_normalisation:  multiply by the per-object ``factors[name]`` (ShapeNet: the
                           factor from the set's metadata; a missing entry is rejected).
    egad:                  scale so the smallest extent of the object's oriented bounding
                           box equals ``egad_width_fraction`` × the gripper's maximum
                           opening (EGAD objects are printed to fit the gripper).
    random_width:          scale so that smallest OBB extent ("width") is drawn
                           uniformly from ``width_range_m`` (GP-net tabletop set; on purpose
                           includes objects too wide to grasp). The draw uses the object's
                           own id-derived generator, so it does not change with the run seed.
    URDF sources: the mesh scale in the URDF is applied first, then this rule.
    """

    rule: Literal["keep", "factor", "revert_normalisation", "egad", "random_width"] = "keep"
    factor: float = Field(1.0, gt=0.0)
    factors: dict[str, float] = Field(default_factory=dict)
    egad_width_fraction: float = Field(0.8, gt=0.0, le=1.0)
    width_range_m: tuple[float, float] = (0.06, 0.10)


class MassRule(_Model):
    """table:   ``table[name]`` kg (names missing from it fall back to density);
    density: volume × ``density`` kg/m³ (None: the config's default density);
    range:   uniform in ``range_kg`` from the object's id-derived generator;
    source:  the mass the source URDF / SDF states (``<inertial><mass>``; a source without
             one is rejected with ``mass:``).
    ``jitter: [a, b]`` multiplies the rule's mass by U(a, b), drawn from the object's own
    generator (as the thesis does for ShapeNet's table masses). Every mass and draw is
    recorded in the object record's ``mass_origin``."""

    rule: Literal["table", "density", "range", "source"] = "density"
    table: dict[str, float] = Field(default_factory=dict)
    density: float | None = Field(None, gt=0.0)
    range_kg: tuple[float, float] = (0.05, 0.5)
    jitter: tuple[float, float] | None = Field(None, description="Multiply the mass by U(a, b) (a <= b, a > 0).")

    @model_validator(mode="after")
    def _jitter(self) -> MassRule:
        if self.jitter is not None and not 0 < self.jitter[0] <= self.jitter[1]:
            raise ValueError(f"mass jitter must satisfy 0 < a <= b, got {self.jitter}")
        return self


class SplitRule(_Model):
    """explicit: names listed under train/val/test (others fall back to hash);
    hash: sha256 of the object id mapped to [0, 1) against ``fractions``."""

    rule: Literal["hash", "explicit"] = "hash"
    fractions: tuple[float, float, float] = (0.70, 0.15, 0.15)
    train: tuple[str, ...] = ()
    val: tuple[str, ...] = ()
    test: tuple[str, ...] = ()

    @model_validator(mode="after")
    def _sum(self) -> SplitRule:
        if abs(sum(self.fractions) - 1.0) > UNIT_SUM_ATOL or min(self.fractions) < 0:
            raise ValueError("split fractions must be >= 0 and sum to 1")
        return self


class ObjectSetManifest(_Model):
    """One object set (``object_sets/<name>.yaml`` or a user's manifest file)."""

    name: str = Field(pattern=r"^[A-Za-z0-9._-]+$")
    description: str = ""
    root: str = Field(".", description="Directory the source paths resolve against, relative to the manifest file "
                                       "(e.g. the user's download); no source path may leave it.")
    source: Source
    scale: ScaleRule = ScaleRule()
    mass: MassRule = MassRule()
    categories: dict[str, str] = Field(
        default_factory=dict, description="fnmatch pattern on the object name -> category (first match wins).")
    default_category: str = "object"
    split: SplitRule = SplitRule()
    exclude: tuple[str, ...] = Field((), description="fnmatch patterns of object names to leave out.")


# ---------------------------------------------------------------- prepared object record
class StablePose(_Model):
    T_plane_obj: list[list[float]] = Field(description="4x4 pose of the object frame resting on the plane z = 0.")
    probability: float = Field(ge=0.0, le=1.0)


class ObjectFiles(_Model):
    urdf: str = "object.urdf"
    visual: str = "visual.obj"
    collision: str = "collision.obj"
    hulls: str = "hulls.npz"


class HullDeviation(_Model):
    """How far the union of the collision hulls stands out of the visual mesh
    (``stages/objects/hull_deviation.py``): outward distance (m) of points sampled on the
    union's surface; 0 where a point lies inside the visual mesh."""

    p99_m: float = Field(ge=0.0, description="99th percentile of the outward deviation (m).")
    max_m: float = Field(ge=0.0, description="Largest outward deviation of the sampled points (m).")
    share_above: float = Field(ge=0.0, le=1.0, description="Share of the union's surface farther out than above_m.")
    above_m: float = Field(gt=0.0, description="The threshold of share_above (m).")
    n_hulls: int = Field(ge=1)
    n_points: int = Field(ge=0, description="Sampled points on the union's surface (inside no other hull).")
    signed: bool = Field(description="False: the visual mesh is open, the unsigned distance was used (an upper bound).")

    def summary(self) -> str:
        """One line for reports and previews, in mm."""
        return (f"hulls stand out p99 {1000 * self.p99_m:.2f} mm, max {1000 * self.max_m:.2f} mm, "
                f"{100 * self.share_above:.1f} % > {1000 * self.above_m:g} mm")


class ObjectRecord(_Model):
    """Per-object record (``record.json`` of an ``objects.prepare`` unit).

    Frame: object frame = centre of mass at the origin. bbox is axis-aligned in that
    frame. ``scale`` is the total factor applied to the source mesh coordinates.
    """

    id: str = Field(pattern=r"^[A-Za-z0-9._-]+$")
    name: str
    set: str
    source: str = Field(description="Source path relative to its set's root, or 'builtin:<generator>/<name>'.")
    source_sha256: str
    category: str
    split: Literal["train", "val", "test"]
    scale: float = Field(gt=0.0)
    mass_kg: float = Field(gt=0.0)
    com_source: list[float] = Field(description="Centre of mass in the scaled source frame (m): the recentring shift.")
    inertia: list[list[float]] = Field(description="3x3 inertia tensor about the COM, object frame (kg m^2).")
    bbox_min: list[float]
    bbox_max: list[float]
    extents_m: list[float]
    volume_m3: float = Field(gt=0.0)
    area_m2: float = Field(gt=0.0)
    watertight: bool
    n_vertices: int
    n_faces: int
    n_hulls: int = Field(ge=1)
    decomposition: Literal["coacd", "source_pieces", "procedural_parts", "single_hull"]
    stable_poses: list[StablePose]
    complexity_entropy: float = Field(ge=0.0, description="EGAD shape complexity: entropy (bits) of the 512-bin angular-deficit histogram.")
    complexity: int = Field(ge=0, le=7, description="Shape-complexity value 0..7.")
    difficulty: float | None = Field(None, description="Grasp difficulty 100*(1 - p75(eps_FC)); larger = harder. Set by objects.grasps.")
    lateral_friction: float
    rolling_friction: float
    spinning_friction: float
    files: ObjectFiles = ObjectFiles()
    notes: list[str] = []
    mass_origin: str | None = Field(None, description="How mass_kg came about: the rule, its inputs and any draw "
                                                      "(None in datasets written before it was recorded).")
    hull_deviation: HullDeviation | None = Field(None, description="Outward deviation of the hulls from the visual mesh "
                                                                   "(None in datasets written before it was measured).")


class GraspSummary(_Model):
    """Attributes of the ``grasps`` group."""

    object_id: str
    n_grasps: int
    n_attempts: int
    n_eps_evaluations: int
    difficulty: float | None
    fc_threshold: float
    gripper: str
    max_opening_m: float
    approach_rule: str = Field(description="How the omega = 0 approach of T_obj_tcp was chosen (stages/grasp_sampling.APPROACH_RULE).")


GRASP_TABLE_LAYOUT = GroupSpec(
    name="grasps",
    description=("Antipodal grasps of one object (SPEC §2), object frame (origin at the COM). "
                 "Row i is one grasp; its approach at omega = 0 is drawn uniformly about the closing axis x "
                 "(one angle per grasp from the unit generator; rule in the approach_rule attribute and "
                 "stages/objects/grasp_sampling.py)."),
    attrs_model="homegrasp.schemas.objects.GraspSummary",
    arrays=(
        ArraySpec(name="contacts", dtype="float64", shape=("N", 2, 3), unit="m", frame="object",
                  description="Contact 1 and contact 2; x of the grasp frame points from 1 to 2."),
        ArraySpec(name="width", dtype="float64", shape=("N",), unit="m", min=0.0,
                  description="Contact distance |c2 - c1| (<= max opening)."),
        ArraySpec(name="eps_fc", dtype="float64", shape=("N",), min=0.0, max=1.0,
                  description="Robust force closure: fraction of perturbed copies in force closure."),
        ArraySpec(name="T_obj_tcp", dtype="float64", shape=("N", 4, 4), unit="m", frame="object",
                  description="TCP pose at omega = 0 (origin = contact midpoint; approach uniform about x)."),
        ArraySpec(name="collision_free", dtype="uint16", shape=("N",), min=0, max=4095,
                  description="Bit k set: the open gripper at omega_k = k*30 deg is collision-free against the object."),
    ),
)
