"""Dataset roots on a real S3-compatible server: moto's standalone server, started by this
module as its own process on a loopback port (``pipeline.testing.LocalS3Server``) and
stopped at the end. Clients get the endpoint and dummy credentials from the environment
(``AWS_ENDPOINT_URL``, as a user would), never an AWS endpoint.

- the same digest on the bucket as in a local directory: 1 worker, 2 workers (a Ray
  cluster writing to a bucket: tests/test_ray_s3_netns.py);
- SIGKILL of a run mid-way, then resume: same digest, no orphaned attempt left;
- scene shards written by ``homegrasp run`` read back with plain zarr-python and
  tensorstore (no homegrasp code), the loader, inspect/stats/export;
- ``check`` (and ``--deep``) on the bucket report what they report on a local copy.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from homegrasp.pipeline.store import open_store
from homegrasp.pipeline.testing import LocalS3Server

from conftest import REPO, TOY_PLUGIN, hg_command, hg_env, invoke_cli, root_digest, s3_environ, toy_run_args

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("s3")]  # one server for the module
moto_server = pytest.importorskip("moto.server", reason="moto[server] is not installed (pip install -e '.[test]')")
SHARD_PLUGIN = REPO / "tests" / "object_store_stages.py"
UNITS = "8"


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    log = tmp_path_factory.mktemp("s3") / "moto.log"
    with LocalS3Server(log=log) as server:
        server.bucket = server.make_bucket("homegrasp-test")
        with s3_environ(server):
            yield server


@pytest.fixture(scope="module")
def reference(toy_digest):
    """Digest of the toy stages (8 units) written to a local directory, in-process."""
    return toy_digest(int(UNITS))


def _url(s3, name: str) -> str:
    return f"{s3.bucket}/{name}-{uuid.uuid4().hex[:8]}"


def _fs():
    import s3fs

    return s3fs.S3FileSystem()


def _orphans(url: str, stage: str) -> list[str]:
    """Attempt prefixes of ``stage`` that no done record names (read with plain s3fs)."""
    fs = _fs()
    fs.invalidate_cache()
    base = url.removeprefix("s3://")
    out = []
    for key_dir in fs.ls(f"{base}/{stage}", detail=False):
        if key_dir.endswith("zarr.json"):
            continue
        key = key_dir.rsplit("/", 1)[-1]
        attempt = json.loads(fs.cat_file(f"{base}/_homegrasp/done/{stage}/{key}.json"))["attempt"]
        out += [a for a in fs.ls(key_dir, detail=False) if not a.endswith("/" + attempt)]
    return out


def test_same_digest_on_the_bucket_as_locally_with_1_and_2_workers(tmp_path, s3, reference, monkeypatch):
    """In-process CLI runs (the s3 fixture put the server's endpoint into this environment).
    (A Ray cluster writing to a bucket, with the same digest: tests/test_ray_s3_netns.py.)"""
    monkeypatch.setenv("HOMEGRASP_TOY_UNITS", UNITS)
    for args in (("--workers", "1"), ("--workers", "2")):
        url = _url(s3, "w" + args[1])
        out = invoke_cli(*toy_run_args(url, *args)).stdout
        assert "17 units ran, 0 failed" in out, out
        assert digest_of_url(url) == reference, args
    assert invoke_cli("digest", url).stdout.split()[0] == reference
    assert _orphans(url, "toy.numbers") == []
    status = invoke_cli("status", url, "--stage-plugin", str(TOY_PLUGIN)).stdout
    assert "toy.numbers          done     8   failed    0   pending     0" in status, status
    assert not (REPO / "s3:").exists() and not (tmp_path / "s3:").exists() and not (Path.cwd() / "s3:").exists()
    missing = invoke_cli(*toy_run_args("s3://no-such-bucket/x"), code=2)
    assert "no-such-bucket/x: cannot write there" in missing.stderr, missing.stderr


def digest_of_url(url: str) -> str:
    """The dataset digest of an object-store root (what ``homegrasp digest URL`` prints)."""
    return open_store(url).dataset_digest()[0]


def test_sigkill_mid_run_then_resume_gives_the_same_digest_and_no_orphans(tmp_path, s3, reference, monkeypatch):
    fs = _fs()
    for _attempt in range(3):
        url = _url(s3, "killed")
        done_dir = f"{url.removeprefix('s3://')}/_homegrasp/done/toy.numbers"
        proc = subprocess.Popen(hg_command(*toy_run_args(url, "--workers", "2")), cwd=REPO,
                                env=hg_env(tmp_path, HOMEGRASP_TOY_DELAY_S="0.5", HOMEGRASP_TOY_UNITS=UNITS, **s3.env()),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:  # kill once the first unit has committed
            fs.invalidate_cache()
            if fs.exists(done_dir) and fs.ls(done_dir, detail=False):
                break
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool workers, like a machine dying
        proc.wait()
        fs.invalidate_cache()
        committed = len(fs.ls(done_dir, detail=False)) if fs.exists(done_dir) else 0
        if not 0 < committed < int(UNITS):
            continue  # the kill did not land mid-stage (machine too slow or too fast): try again
        # The killed run's lock stays behind; its owner is dead (same host), so it is taken over
        # by creating the next lock generation (a conditional create on the server).
        with monkeypatch.context() as env:
            env.setenv("HOMEGRASP_TOY_UNITS", UNITS)
            out = invoke_cli(*toy_run_args(url, "--workers", "2")).stdout
        assert "took over a stale lock of run" in out, out
        assert f"{17 - committed} units ran, 0 failed" in out, out
        assert digest_of_url(url) == reference
        assert _orphans(url, "toy.numbers") == [] and _orphans(url, "toy.sums") == []
        return
    pytest.fail("no kill landed mid-run in 3 tries: the test would prove nothing")


def test_shards_read_back_with_plain_zarr_and_tensorstore(tmp_path, s3):
    import s3fs
    import tensorstore as ts
    import zarr

    from homegrasp.pipeline.io.export_gpnetplus import export_dataset
    from homegrasp.stages.dataset.dataset_stats import compute_stats
    from homegrasp.stages.dataset.inspection import render_inspection
    from homegrasp.training.loader import GraspDataset

    url, local = _url(s3, "shards"), tmp_path / "local"
    for root, workers in ((url, "2"), (str(local), "1")):
        invoke_cli("run", "--preset", "tiny", "--out", root, "--stages", "scenes.simulate", "--stage-plugin",
                   str(SHARD_PLUGIN), "--workers", workers, "--set", "store.images_per_zarr_shard=2")
    assert digest_of_url(url) == root_digest(local)
    # Plain zarr-python + s3fs: the done record names the unit's attempt prefix.
    fs = s3fs.S3FileSystem()
    bucket, prefix = url.removeprefix("s3://").split("/", 1)
    record = json.loads(fs.cat_file(f"{bucket}/{prefix}/_homegrasp/done/scenes.simulate/train-00001.json"))
    unit = f"{prefix}/scenes.simulate/train-00001/{record['attempt']}"
    group = zarr.open_group(f"s3://{bucket}/{unit}", mode="r", zarr_format=3)
    expected = zarr.open_group(str(local / "scenes.simulate" / "train-00001"), mode="r")
    depth = np.asarray(group["images/depth_noisy"][...])
    np.testing.assert_array_equal(depth, expected["images/depth_noisy"][...])
    np.testing.assert_array_equal(group["grasps/quat_cam"][...], expected["grasps/quat_cam"][...])
    assert group.attrs["unit_key"] == "train-00001"
    # tensorstore's own S3 driver and zarr3 driver read the same sharded array.
    spec = {"driver": "zarr3", "kvstore": {"driver": "s3", "bucket": bucket, "path": f"{unit}/images/depth_noisy/",
                                           "endpoint": s3.endpoint, "aws_region": "us-east-1"}}
    np.testing.assert_array_equal(ts.open(spec, read=True).result().read().result(), depth)
    # Image stacks stay zarr-3 sharded: 3 images at 2 per shard are 2 objects per image array.
    objects = [p.removeprefix(f"{bucket}/{unit}/") for p in fs.find(f"{bucket}/{unit}")]
    assert sorted(o for o in objects if o.startswith("images/depth_noisy/c/")) == [
        "images/depth_noisy/c/0/0/0", "images/depth_noisy/c/1/0/0"]
    assert len(objects) == len(list(p for p in (local / "scenes.simulate/train-00001").rglob("*") if p.is_file()))
    # The loader, inspect, stats and export read the bucket like the local directory.
    remote_ds, local_ds = GraspDataset(url, "train"), GraspDataset(str(local), "train")
    assert len(remote_ds) == len(local_ds) == 6
    for name in ("input", "success", "quat"):
        np.testing.assert_array_equal(remote_ds[4][name], local_ds[4][name])
    assert render_inspection(url, "train-00001", 2) == render_inspection(local, "train-00001", 2)
    assert compute_stats(url)["splits"] == compute_stats(local)["splits"]
    assert export_dataset(url, tmp_path / "exp_s3") == export_dataset(local, tmp_path / "exp_local") == {"train": 6}
    files = sorted(p.relative_to(tmp_path / "exp_local") for p in (tmp_path / "exp_local").rglob("*") if p.is_file())
    assert files and all((tmp_path / "exp_s3" / f).read_bytes() == (tmp_path / "exp_local" / f).read_bytes()
                         for f in files)


def test_check_on_the_bucket_reports_what_it_reports_locally(tmp_path, s3):
    import s3fs

    from homegrasp.pipeline.check import check_path
    from homegrasp.registry import REGISTRY

    from shard_fixtures import build_valid_root

    url, local = _url(s3, "valid"), tmp_path / "valid"
    build_valid_root(url)  # committed through the object-store protocol (upload, then done record)
    build_valid_root(local)
    remote_res, local_res = check_path(url, REGISTRY), check_path(local, REGISTRY)
    assert (remote_res.units, remote_res.arrays) == (local_res.units, local_res.arrays) and remote_res.units == 4
    assert remote_res.violations == local_res.violations == []
    # Streamed unit by unit: with a window of one byte each batch is one unit, so the local
    # copies held at once are the largest unit, not the root.
    streamed = check_path(url, REGISTRY, window_bytes=1)
    assert (streamed.units, streamed.arrays, streamed.violations) == (4, local_res.arrays, [])
    unit_bytes = [sum(p.stat().st_size for p in (local / s / k).rglob("*") if p.is_file())
                  for s, k in (("objects.prepare", "blocks--a"), ("objects.prepare", "blocks--b"),
                               ("furniture.annotate", "table-000"), ("scenes.simulate", "train-00000"))]
    assert streamed.peak_local_bytes == max(unit_bytes) < sum(unit_bytes)
    # A corrupted object is a digest violation at its URL, not a crash.
    store = open_store(url)
    rel = store.unit_relpath("scenes.simulate", "train-00000")
    s3fs.S3FileSystem().pipe_file(f"{url.removeprefix('s3://')}/{rel}/images/depth_noisy/c/0/0/0", b"garbage")
    proc = invoke_cli("check", url, code=1)
    assert f"VIOLATION {url}/{rel}: digest mismatch" in proc.stdout, proc.stdout


def _upload_root(local: Path, url: str) -> None:
    """Commit every unit of the local root ``local`` into the object-store root ``url`` through
    the store protocol (attempt upload, then the done record), with the same records."""
    from homegrasp.pipeline.store import LocalStore

    src, dst = LocalStore(local), open_store(url)
    fs, base = _fs(), url.removeprefix("s3://")
    fs.put(str(local / "zarr.json"), f"{base}/zarr.json")
    for stage in src.done_stages():
        if (local / stage / "zarr.json").is_file():
            fs.put(str(local / stage / "zarr.json"), f"{base}/{stage}/zarr.json")
        for key, rec in src.done_records(stage).items():
            tmp = dst.new_tmp_dir(stage, key)
            shutil.copytree(local / stage / key, tmp, dirs_exist_ok=True)
            assert dst.commit(tmp, rec) == "committed"


def test_check_and_deep_check_stream_a_real_dataset_on_the_bucket(tmp_path, s3, tiny_dataset, monkeypatch):
    """The tiny dataset committed into the bucket: ``check`` and ``check --deep`` on the URL
    find what they find on the local root, violation paths under the URL; ``--deep`` reads
    the sampled shards where they are (no shard is copied to local disk) and releases the
    objects' copies, so the host cache holds only released object units afterwards."""
    from homegrasp.pipeline.check import check_path
    from homegrasp.pipeline.input_cache import InputCache
    from homegrasp.pipeline.store import LocalStore
    from homegrasp.registry import REGISTRY
    from homegrasp.schemas.config.check import DeepCheckConfig
    from homegrasp.stages.scenes.deep_check import check_deep

    cache = tmp_path / "cache"
    monkeypatch.setenv("HOMEGRASP_CACHE", str(cache))
    url = _url(s3, "tiny")
    _upload_root(tiny_dataset, url)
    assert digest_of_url(url) == root_digest(tiny_dataset)
    remote, local = check_path(url, REGISTRY, window_bytes=1), check_path(tiny_dataset, REGISTRY)
    assert (remote.units, remote.arrays, remote.violations) == (local.units, local.arrays, [])
    assert remote.split_counts == local.split_counts
    sizes = [sum(p.stat().st_size for p in d.rglob("*") if p.is_file())
             for s in LocalStore(tiny_dataset).done_stages() for d in (tiny_dataset / s).iterdir()
             if d.is_dir() and not d.name.startswith(".")]
    assert remote.peak_local_bytes <= max(sizes) < sum(sizes)
    cfg = DeepCheckConfig(sample_images=6, seed=1)
    deep_remote, deep_local = check_deep(url, cfg), check_deep(tiny_dataset, cfg)
    assert deep_remote.images == deep_local.images == 6
    assert (deep_remote.instances, deep_remote.grasps) == (deep_local.instances, deep_local.grasps)
    assert [v.message for v in deep_remote.violations] == [v.message for v in deep_local.violations]
    entries = InputCache(cache / "units", 0).entries()
    assert entries and {e.stage for e in entries} <= {"objects.prepare", "objects.grasps"}
    assert not any(e.in_use for e in entries)
    # A damaged shard on the bucket is a digest violation at its URL.
    store = open_store(url)
    rel = store.unit_relpath("scenes.simulate", "train-00000")
    obj = next(p for p in _fs().find(f"{url.removeprefix('s3://')}/{rel}") if "/images/" in p)
    _fs().pipe_file(obj, b"garbage")
    proc = invoke_cli("check", url, code=1)
    assert f"VIOLATION {url}/{rel}: digest mismatch" in proc.stdout, proc.stdout


SCALE_PLUGIN = REPO / "tests" / "scale_stages.py"


def _unit_gets(log: Path, since: int, name: str) -> int:
    """GET requests for objects called ``name`` that the server logged after byte ``since`` of its log."""
    with log.open("rb") as f:
        f.seek(since)
        return sum(1 for line in f.read().decode(errors="replace").splitlines() if '"GET ' in line and name in line)


def test_check_verifies_layout_free_units_by_the_listing_and_finds_each_damaged_object(tmp_path, s3, monkeypatch):
    """A stage without layouts or checks (``scale.trivial``: one JSON file per unit) is checked on
    the bucket without downloading a unit or fetching a done record: the listing's sizes and ETags
    against those the records hold from the commit (and the stage index the run wrote). Each kind
    of damage is a violation at the object's URL with what differs; a record from before records
    held their objects is downloaded and digest-verified; ``--deep`` downloads every unit."""
    import s3fs

    from homegrasp.pipeline.check import check_path
    from homegrasp.pipeline.store import digest_dir
    from homegrasp.registry import REGISTRY
    from homegrasp.schemas.records import DoneRecord

    monkeypatch.setenv("HOMEGRASP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("HOMEGRASP_SCALE_UNITS", "8")
    url, stage, plugin = _url(s3, "listed"), "scale.trivial", str(SCALE_PLUGIN)
    out = invoke_cli("run", "--preset", "tiny", "--out", url, "--stages", stage, "--stage-plugin", plugin,
                     "--workers", "1").stdout
    assert "8 units ran, 0 failed" in out, out
    store = open_store(url)
    # A unit of two objects, committed through the store (the stage writes one per unit).
    tmp = store.new_tmp_dir(stage, "m0000000")
    (tmp / "value.json").write_text('{"value": 1}')
    (tmp / "extra").mkdir()
    (tmp / "extra" / "part.bin").write_bytes(bytes(range(200)))
    assert store.commit(tmp, DoneRecord(stage=stage, key="m0000000", fingerprint="f" * 64, digest=digest_dir(tmp),
                                        seed_entropy=[1])) == "committed"
    rec = store.read_done(stage, "t0000000")
    assert rec is not None and set(rec.objects) == {"value.json"} and rec.objects["value.json"][0] > 0
    registry = REGISTRY.with_plugins((plugin,))
    log = s3.log
    since = log.stat().st_size
    clean = check_path(url, registry)
    assert (clean.units, clean.listed_units, clean.violations, clean.peak_local_bytes) == (9, 9, [], 0)
    assert _unit_gets(log, since, "value.json") == 0 and _unit_gets(log, since, f"/done/{stage}/t") == 0

    fs, base = s3fs.S3FileSystem(), url.removeprefix("s3://")

    def obj(key: str, name: str = "value.json") -> str:
        return f"{store.unit_url(stage, key)}/{name}"

    def raw(u: str) -> str:
        return u.removeprefix("s3://")

    truncated, altered, emptied, stray = obj("t0000001"), obj("t0000002"), obj("t0000003"), obj("t0000004", "stray.bin")
    missing = obj("m0000000", "extra/part.bin")
    short = fs.cat_file(raw(truncated))
    fs.pipe_file(raw(truncated), short[:-3])
    data = fs.cat_file(raw(altered))
    fs.pipe_file(raw(altered), data[:-2] + (b"0" if data[-2:-1] != b"0" else b"1") + data[-1:])
    emptied_unit = store.unit_url(stage, "t0000003")
    fs.rm_file(raw(emptied))
    fs.pipe_file(raw(stray), b"stray")
    fs.rm_file(raw(missing))
    # A record from before records held their objects: downloaded and verified by its digest.
    old = store.read_done(stage, "t0000005")
    fs.pipe_file(f"{base}/_homegrasp/done/{stage}/t0000005.json",
                 json.dumps(old.model_dump(mode="json", exclude={"objects"})).encode())
    fs.invalidate_cache()
    res = check_path(url, registry)
    found = {(v.path, v.message) for v in res.violations}
    assert found == {
        (truncated, f"object truncated or rewritten: {len(short) - 3} bytes, {len(short)} at commit"),
        (altered, f"object changed since commit: ETag {fs.info(raw(altered))['ETag'].strip(chr(34))}, "
                  f"{store.read_done(stage, 't0000002').objects['value.json'][1]} at commit"),
        (emptied_unit, f"done record without unit data (attempt {emptied_unit.rsplit('/', 1)[1]} missing)"),
        (stray, "object not in the done record (added after the commit)"),
        (missing, "object missing (200 bytes at commit)"),
    }, found
    assert res.units == 9 and res.listed_units == 7 and res.peak_local_bytes > 0  # t0000005 downloaded, clean
    proc = invoke_cli("check", url, "--stage-plugin", plugin, code=1)
    assert f"VIOLATION {truncated}: object truncated or rewritten" in proc.stdout, proc.stdout
    assert "checked 9 units, 0 arrays: 5 violations" in proc.stdout, proc.stdout
    # --deep reads every unit's bytes: the damaged ones are digest mismatches of their units.
    since = log.stat().st_size
    deep = check_path(url, registry, read_all=True)
    assert deep.listed_units == 0 and deep.units == 9
    assert _unit_gets(log, since, "value.json") == 8  # the 9 units' value.json but t0000003's (removed)
    assert _unit_gets(log, since, f"/done/{stage}/t") == 1  # t0000005's rewritten record; the others indexed
    assert {v.path for v in deep.violations if v.message.startswith("digest mismatch")} == {
        store.unit_url(stage, k) for k in ("t0000001", "t0000002", "t0000004", "m0000000")}
    # An index entry that no longer describes its (unchanged) record is reported at the index.
    index_rel = f"_homegrasp/index/{stage}.json"
    index = json.loads(store.read_text(index_rel))
    assert index["version"] == 2 and index["entries"]["t0000006"][4] == store.read_done(stage, "t0000006").attempt
    index["entries"]["t0000006"][5] = "0" * 32
    store.write_json(index_rel, index)
    res = check_path(url, registry)
    assert (store.location(index_rel), "entry t0000006 does not match its done record (same record ETag, other "
            "objects): the index is damaged; the next writer run rebuilds it once it is removed") in {
        (v.path, v.message) for v in res.violations}
