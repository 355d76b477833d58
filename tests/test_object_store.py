"""Object-store roots, fast tier: the rename-free commit protocol, garbage collection and
URL arguments, on fsspec's in-process ``memory://`` filesystem (the real S3 server is
exercised in tests/test_object_store_s3.py; the generation lock, like every behaviour both
backends share, in tests/test_store_conformance.py)."""

from __future__ import annotations

import json
import subprocess
import uuid

import fsspec
import numpy as np
import pytest
import zarr

from homegrasp.pipeline.engine import run_pipeline
from homegrasp.pipeline.stage import StageRegistry
from homegrasp.pipeline.store import RootError, digest_dir, open_store, parse_root
from homegrasp.schemas.config import load_config
from homegrasp.schemas.layout import done_relpath
from homegrasp.schemas.records import DoneRecord

from conftest import REPO, TOY_PLUGIN, hg_command, hg_env

TOY = ["toy.numbers", "toy.sums", "toy.total"]
EMPTY = StageRegistry((), module="homegrasp.registry")


@pytest.fixture
def mem_url():
    url = f"memory://hg-{uuid.uuid4().hex[:10]}/root"
    yield url
    fs = fsspec.filesystem("memory")
    if fs.exists(url):
        fs.rm(url, recursive=True)


def _run(root, tmp_path, **kw):
    cfg = load_config("tiny")
    return run_pipeline(cfg, root, EMPTY, stages=TOY, workers=1, plugins=(str(TOY_PLUGIN),),
                        cache_dir=tmp_path / "cache", show_progress=False, echo=lambda s: None, **kw)


def _record(stage: str, key: str, fingerprint: str, digest: str) -> DoneRecord:
    return DoneRecord(stage=stage, key=key, fingerprint=fingerprint, digest=digest, seed_entropy=[1])


def test_memory_root_matches_local_digest_and_units_resolve_through_done_records(tmp_path, mem_url):
    report = _run(mem_url, tmp_path)
    assert report.ran == 13 and report.failed == 0
    local = tmp_path / "local"
    _run(local, tmp_path)
    remote, local_store = open_store(mem_url, cache_dir=tmp_path / "cache"), open_store(local)
    assert remote.dataset_digest() == local_store.dataset_digest()
    rec = remote.read_done("toy.numbers", "u002")
    assert rec is not None and len(rec.attempt) == 16
    # The unit lives under its attempt prefix, and the only attempt of it is the committed one.
    fs = fsspec.filesystem("memory")
    assert fs.ls(f"{mem_url}/toy.numbers/u002", detail=False) == [f"/{mem_url[9:]}/toy.numbers/u002/{rec.attempt}"]
    values = zarr.open_group(remote.unit_url("toy.numbers", "u002") + "/numbers", mode="r")["values"][...]
    np.testing.assert_array_equal(values, zarr.open_group(str(local / "toy.numbers/u002/numbers"))["values"][...])
    # A local copy for Path-based readers is verified against the record's digest.
    copy = remote.unit_dir("toy.numbers", "u002")
    assert digest_dir(copy) == rec.digest == local_store.read_done("toy.numbers", "u002").digest
    assert _run(mem_url, tmp_path).ran == 0  # committed units are recognised on the object store
    log = fs.ls(f"{mem_url}/_homegrasp/logs", detail=False)
    assert len(log) == 2 and b'"run_end"' in fs.cat_file(log[0])


def test_two_attempts_of_one_unit_cannot_both_win_and_losers_are_collected(tmp_path, mem_url):
    store = open_store(mem_url, cache_dir=tmp_path / "cache")
    attempts = []
    for _i in range(2):
        tmp = store.new_tmp_dir("toy.numbers", "u000")
        assert not str(tmp).startswith("memory")  # attempts are written locally, then uploaded
        (tmp / "a.json").write_text(json.dumps({"same": 1}))
        attempts.append((tmp, _record("toy.numbers", "u000", "fp1", digest_dir(tmp))))
    assert store.commit(*attempts[0]) == "committed"
    assert store.commit(*attempts[1]) == "duplicate"
    fs = fsspec.filesystem("memory")
    assert len(fs.ls(f"{mem_url}/toy.numbers/u000", detail=False)) == 1  # the loser deleted its objects
    winner = store.read_done("toy.numbers", "u000").attempt
    # An attempt that uploaded but never got its record (a killed worker) is garbage for the next run.
    fs.pipe_file(f"{mem_url}/toy.numbers/u000/deadbeefdeadbeef/a.json", b"{}")
    fs.pipe_file(f"{mem_url}/toy.numbers/u001/0123456789abcdef/a.json", b"{}")
    fs.pipe_file(f"{mem_url}/toy.numbers/zarr.json", b"{}")
    assert store.clean_tmp("toy.numbers") == 2
    assert fs.ls(f"{mem_url}/toy.numbers/u000", detail=False)[0].endswith(winner)
    assert fs.exists(f"{mem_url}/toy.numbers/zarr.json") and not fs.exists(f"{mem_url}/toy.numbers/u001")
    # A different fingerprint (the configuration changed) replaces the record; different data
    # for the same fingerprint is a bug of the stage, reported, never a silent overwrite.
    tmp = store.new_tmp_dir("toy.numbers", "u000")
    (tmp / "a.json").write_text("new")
    assert store.commit(tmp, _record("toy.numbers", "u000", "fp2", digest_dir(tmp))) == "committed"
    assert store.read_done("toy.numbers", "u000").fingerprint == "fp2"
    tmp = store.new_tmp_dir("toy.numbers", "u000")
    (tmp / "a.json").write_text("other")
    with pytest.raises(RuntimeError, match="not deterministic"):
        store.commit(tmp, _record("toy.numbers", "u000", "fp2", digest_dir(tmp)))
    assert store.clean_tmp("toy.numbers") == 1  # the fp1 attempt
    assert store.unit_dir("toy.numbers", "u000").joinpath("a.json").read_text() == "new"


def test_a_corrupted_object_is_caught_by_the_digest(tmp_path, mem_url):
    _run(mem_url, tmp_path)
    store = open_store(mem_url, cache_dir=tmp_path / "cache2")
    rel = store.unit_relpath("toy.sums", "u001")
    fsspec.filesystem("memory").pipe_file(f"{mem_url}/{rel}/sum.json", b'{"sum": 0}')
    with pytest.raises(ValueError, match="digest mismatch"):
        store.unit_dir("toy.sums", "u001")


def test_root_arguments_reject_what_the_writer_cannot_honour(tmp_path, mem_url):
    assert parse_root("s3://bucket/prefix/") == "s3://bucket/prefix"
    assert parse_root(str(tmp_path / "x")) == str(tmp_path / "x")
    for bad, why in (("s3:/bucket/prefix", "missing '//'"), ("nosuchscheme://b/p", "unknown URL scheme"),
                     ("s3://", "give a bucket")):
        with pytest.raises(RootError, match=why):
            parse_root(bad)
    with pytest.raises(RootError, match="read-only"):
        _run("http://127.0.0.1:9/dataset", tmp_path)
    with pytest.raises(RootError, match="--workers 1"):
        run_pipeline(load_config("tiny"), mem_url, EMPTY, stages=TOY, workers=2, plugins=(str(TOY_PLUGIN),),
                     cache_dir=tmp_path / "cache", show_progress=False, echo=lambda s: None)
    # The CLI: a mangled URL is a usage error and creates no local folder named "s3:".
    proc = subprocess.run(hg_command("run", "--preset", "tiny", "--out", "s3:/bucket/prefix"), cwd=tmp_path,
                          env=hg_env(tmp_path, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "missing '//'" in proc.stderr, proc.stderr
    assert not (tmp_path / "s3:").exists()
    assert done_relpath("a", "b") == "_homegrasp/done/a/b.json"
