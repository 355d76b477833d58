"""Mass rules of an object set (schemas.objects.MassRule): source, table x U(a, b), range,
density -- each mass and draw recorded in the object record."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from homegrasp.object_sets import resolve_set
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.schemas.config import load_config
from homegrasp.schemas.objects import MassRule
from homegrasp.stages.objects.object_preparation import prepare_object
from homegrasp.stages.objects.procedural_objects import id_rng

CFG = load_config("tiny")
URDF = """<robot name="{name}"><link name="base">{inertial}
  <visual><geometry><mesh filename="box.obj"/></geometry></visual>
  <collision><geometry><mesh filename="box.obj"/></geometry></collision></link></robot>"""
SDF = """<sdf version="1.6"><model name="m"><link name="l"><inertial><mass>0.61</mass></inertial></link></model></sdf>"""


@pytest.fixture()
def objects_dir(tmp_path) -> Path:
    trimesh.creation.box((0.05, 0.03, 0.07)).export(tmp_path / "box.obj")
    (tmp_path / "heavy.urdf").write_text(URDF.format(name="heavy", inertial='<inertial><mass value="0.37"/></inertial>'))
    (tmp_path / "bare.urdf").write_text(URDF.format(name="bare", inertial=""))
    return tmp_path


def _prepare(d: Path, source: str, mass: str) -> dict:
    (d / "set.yaml").write_text(f"name: mine\nsource: {source}\nmass: {mass}\n")
    out = {}
    for e in resolve_set(str(d / "set.yaml")):
        try:
            out[e.name] = prepare_object(e, CFG, d / "cache")[0]
        except UnitRejected as exc:
            out[e.name] = exc
    return out


def test_source_rule_reads_the_urdf_mass_and_rejects_where_there_is_none(objects_dir):
    recs = _prepare(objects_dir, "{kind: files, files: [heavy.urdf, bare.urdf, box.obj]}", "{rule: source}")
    assert recs["heavy"].mass_kg == 0.37 and recs["heavy"].mass_origin == "source heavy.urdf 0.37 kg"
    assert isinstance(recs["bare"], UnitRejected)
    assert str(recs["bare"]).startswith("mass: rule 'source' needs a mass in the source file; bare.urdf states no")
    assert isinstance(recs["box"], UnitRejected) and "is not a URDF or SDF" in str(recs["box"])


def test_source_mass_reader_knows_sdf(tmp_path):
    from homegrasp.pipeline.io.objects import read_source_mass

    (tmp_path / "model.sdf").write_text(SDF)
    assert read_source_mass(tmp_path / "model.sdf") == 0.61


def test_table_times_uniform_jitter_from_the_objects_own_generator(objects_dir):
    for n in ("a", "b", "c"):
        trimesh.creation.box((0.05, 0.03, 0.07)).export(objects_dir / f"{n}.obj")
    src = "{kind: files, files: [a.obj, b.obj, c.obj]}"
    recs = _prepare(objects_dir, src, "{rule: table, table: {a: 0.2, b: 0.2}, jitter: [0.8, 1.2]}")
    for n in ("a", "b"):
        factor = id_rng(f"mine--{n}/mass").uniform(0.8, 1.2)
        assert recs[n].mass_kg == pytest.approx(0.2 * factor, rel=1e-12)
        assert recs[n].mass_origin.startswith("table 0.2 kg, x jitter U(0.8, 1.2) drew ")
    assert recs["a"].mass_kg != recs["b"].mass_kg  # one draw per object
    # no table entry: the density mass, jittered too
    vol = 0.05 * 0.03 * 0.07
    assert recs["c"].mass_origin.startswith("table has no entry, density 500 kg/m^3")
    assert 0.8 * 500 * vol <= recs["c"].mass_kg <= 1.2 * 500 * vol
    again = _prepare(objects_dir, src, "{rule: table, table: {a: 0.2, b: 0.2}, jitter: [0.8, 1.2]}")
    assert [again[n].mass_kg for n in "abc"] == [recs[n].mass_kg for n in "abc"]  # independent of anything else


def test_range_and_density_are_recorded(objects_dir):
    rng = _prepare(objects_dir, "{kind: files, files: [box.obj]}", "{rule: range, range_kg: [0.4, 0.6]}")["box"]
    assert rng.mass_kg == pytest.approx(id_rng("mine--box/mass").uniform(0.4, 0.6))
    assert rng.mass_origin.startswith("range U(0.4, 0.6) kg drew ")
    dens = _prepare(objects_dir, "{kind: files, files: [box.obj]}", "{rule: density, density: 1000}")["box"]
    assert dens.mass_kg == pytest.approx(1000 * 0.05 * 0.03 * 0.07)
    assert np.isclose(dens.volume_m3, 0.05 * 0.03 * 0.07)


def test_jitter_must_be_a_positive_interval():
    with pytest.raises(ValidationError, match="jitter"):
        MassRule(rule="table", jitter=(0.0, 1.0))
    with pytest.raises(ValidationError, match="jitter"):
        MassRule(rule="table", jitter=(1.2, 0.8))
