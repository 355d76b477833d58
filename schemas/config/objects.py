"""Configuration of object preparation (SPEC §2). Owned by the objects stage."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .base import Section


class CoacdParams(Section):
    """CoACD parameters; the fast profile is PLATFORM_NOTES' ~15 s profile."""

    threshold: float = 0.1
    mcts_iterations: int = 50
    mcts_nodes: int = 10
    resolution: int = 1000
    preprocess_resolution: int = 30
    max_convex_hull: int = 16
    decimate: bool = True
    max_ch_vertex: int = 64


COACD_PROFILES: dict[str, CoacdParams] = {
    "fast": CoacdParams(),
    # the refinement steps (``objects.coacd_refine``), measured on pybullet's duck / bunny / mug
    "fine": CoacdParams(threshold=0.05, max_convex_hull=32, preprocess_resolution=50),
    "finer": CoacdParams(threshold=0.03, max_convex_hull=64, preprocess_resolution=50, resolution=2000),
    # measured on the OCRTOC scans whose hulls stay outside the bound after ``finer``: the spoon
    # (thin; p99 2.16 -> 1.27 mm, 8 -> 25 hulls, 13 CPU-s) and the bowl (64 hulls, finer's cap)
    "finest": CoacdParams(threshold=0.02, max_convex_hull=128, preprocess_resolution=50, resolution=2000),
    "quality": CoacdParams(threshold=0.05, mcts_iterations=150, mcts_nodes=20, resolution=2000,
                           preprocess_resolution=50, max_convex_hull=-1, decimate=False, max_ch_vertex=256),
}


CoacdProfile = Literal["fast", "fine", "finer", "finest", "quality"]


class ObjectSelectConfig(Section):
    """Complexity-balanced object selection (thesis §5.2.1), stage ``objects.select``.

    Up to ``per_complexity`` objects per EGAD shape-complexity value in ``levels``
    (inclusive) are drawn (seeded) from the sets of the first tier of ``fill_from``; values
    the first tier cannot fill are topped up from the next tier, and so on. A tier is a set
    name or a list of set names; an empty ``fill_from`` is one tier of all ``objects.sets``.
    Objects without any sampled grasp (no difficulty) are never drawn. Scenes use only the
    selected objects.
    """

    per_complexity: int = Field(20, ge=1)
    levels: tuple[int, int] = Field((0, 7), description="Lowest and highest complexity value drawn (inclusive).")
    fill_from: tuple[str | tuple[str, ...], ...] = Field((), description="Tiers of set names, in priority order.")

    @model_validator(mode="after")
    def _levels(self) -> ObjectSelectConfig:
        lo, hi = self.levels
        if not 0 <= lo <= hi <= 7:
            raise ValueError(f"levels must satisfy 0 <= lo <= hi <= 7, got {self.levels}")
        return self

    def tiers(self, sets: tuple[str, ...]) -> list[list[str]]:
        """The tiers as lists of set names (``sets``: ``objects.sets``, for an empty fill_from)."""
        if not self.fill_from:
            return [list(sets)]
        return [[t] if isinstance(t, str) else list(t) for t in self.fill_from]


class ObjectsConfig(Section):
    sets: tuple[str, ...] = Field(("procedural-household", "blocks", "pybullet-household"),
                                  description="Built-in set names or paths to set manifests (YAML).")
    max_per_set: int | None = Field(None, ge=1, description="Keep at most this many objects of each set (deterministic).")
    coacd_profile: CoacdProfile = "fast"
    coacd_refine: tuple[CoacdProfile, ...] = Field(
        ("fine", "finer", "finest"), description="CoACD profiles tried in turn while the hulls stand out of the visual surface by "
                                       "more than the hull bound (hull_p99_bound_m / hull_max_bound_m); hulls "
                                       "that are not CoACD's (source pieces, one hull) get coacd_profile first. Empty: "
                                       "measure only.")
    hull_p99_bound_m: float = Field(0.002, gt=0.0, description="Bound on the 99th percentile of the hulls' outward "
                                                               "deviation from the visual mesh (m).")
    hull_max_bound_m: float = Field(0.004, gt=0.0, description="Bound on the largest outward deviation (m).")
    hull_tighten: bool = Field(True, description="Where the bound fails, also try each candidate's hulls cut back to the "
                                                 "solid they cover (conv(mesh ∩ hull): the union still covers the mesh "
                                                 "and stands out no farther).")
    hull_skip_factor: float = Field(
        5.0, ge=1.0, description="Where a candidate's p99 exceeds this many times hull_p99_bound_m, the next "
                                 "refinement rung is skipped (one at a time, never the last): one rung does not "
                                 "close so wide a gap.")
    max_hull_deviation_m: float | None = Field(
        None, gt=0.0, description="Reject an object whose hulls still deviate by more than this (max, m) after refinement "
                                  "(None: prepare it with a 'hull deviation' note).")
    surface_wall_thickness_m: float = Field(
        0.003, gt=0.0, le=0.02, description="An open single-sided surface is made a solid wall this thick, grown "
                                            "against its face normals (m); the rendered mesh is unchanged.")
    lateral_friction: float = Field(1.0, ge=0.0)
    rolling_friction: float = Field(0.001, ge=0.0)
    spinning_friction: float = Field(0.001, ge=0.0)
    default_density: float = Field(500.0, gt=0.0, description="kg/m^3, used when a set gives no mass rule.")
    max_stable_poses: int = Field(25, ge=1)
    min_stable_pose_probability: float = Field(0.01, ge=0.0, le=1.0)
    max_extent_m: float = Field(1.0, gt=0.0, description="Objects larger than this are rejected (wrong units).")
    min_extent_m: float = Field(0.005, gt=0.0, description="Objects smaller than this are rejected.")
    complexity_edge_fraction: float = Field(
        0.05, gt=0.0, le=1.0, description="Subdivide to edges <= this fraction of the bbox diagonal before the angular-deficit histogram.")
    complexity_bits_per_level: float = Field(1.0, gt=0.0, description="Entropy bits per shape-complexity value (0..7).")
    repair_max_volume_change: float = Field(
        0.02, gt=0.0, le=0.1, description="Voxel re-meshing (last-resort repair of a non-manifold mesh) is accepted only "
                                          "if the enclosed volume changes by at most this fraction.")
    select: ObjectSelectConfig | None = Field(None, description="Complexity-balanced selection (None: every object).")
    convex_volume_ratio: float = Field(0.98, gt=0.0, le=1.0, description="volume/hull volume above this: one hull, no CoACD.")

    @model_validator(mode="after")
    def _select_sets(self) -> ObjectsConfig:
        if self.select is not None:
            unknown = sorted({n for tier in self.select.tiers(self.sets) for n in tier} - set(self.sets))
            if unknown:
                raise ValueError(f"objects.select.fill_from names sets not in objects.sets: {unknown}")
        return self
