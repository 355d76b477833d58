"""The store's conformance tests: every backend of the ``Store`` protocol passes the same
tests (``pipeline/store/``): a local directory (``LocalStore``), fsspec's in-process
``memory://`` filesystem and a real S3-compatible server process (``ObjectStore``; the moto
server of tests/test_object_store_s3.py, on loopback, slow tier).

Covered: commit atomicity (nothing visible before the done record; a second attempt is a
duplicate; concurrent attempts leave one whole unit; other data under the same fingerprint
is refused), done and failure records, listings, the dataset digest, digest verification
(a corrupted unit raises ``UnitCorrupt``), and the run lock (acquire, heartbeat, refusal of
a second live writer, stale takeover, a race of contenders for a stale lock).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import threading
import time
import uuid
from pathlib import Path

import fsspec
import pytest

from homegrasp.pipeline.store import (
    InvalidKey,
    LocalStore,
    LockHeld,
    NonDeterministicUnit,
    NotCommitted,
    ObjectStore,
    Store,
    UnitCorrupt,
    digest_dir,
    open_store,
)
from homegrasp.pipeline.store.records import DoneEntry
from homegrasp.schemas.layout import done_relpath
from homegrasp.schemas.records import DoneRecord, FailureRecord

from test_object_store_s3 import s3  # noqa: F401 - the S3 server fixture (module scope)

STAGE = "toy.numbers"
BACKENDS = ["local", "memory", pytest.param("s3", marks=pytest.mark.slow)]


@pytest.fixture(params=BACKENDS)
def store(request, tmp_path) -> Store:
    """A fresh, empty root on each backend (local copies of object-store units in ``tmp_path``)."""
    cache = tmp_path / "cache"
    if request.param == "local":
        return open_store(tmp_path / "root")
    if request.param == "memory":
        url = f"memory://hg-{uuid.uuid4().hex[:10]}/root"
        request.addfinalizer(lambda: _remove_memory_root(url))
        return open_store(url, cache_dir=cache)
    server = request.getfixturevalue("s3")
    return open_store(f"{server.bucket}/conformance-{uuid.uuid4().hex[:8]}", cache_dir=cache)


def _remove_memory_root(url: str) -> None:
    fs = fsspec.filesystem("memory")
    if fs.exists(url):
        fs.rm(url, recursive=True)


def _raw_write(url: str, data: bytes) -> None:
    """Overwrite a file behind the store's back (a local path or a URL), as a disk or bucket fault would."""
    fs, path = fsspec.core.url_to_fs(url)
    fs.pipe_file(path, data)
    fs.invalidate_cache()


def _attempt(store: Store, key: str, files: dict[str, str], fingerprint: str = "fp1") -> tuple[Path, DoneRecord]:
    tmp = store.new_tmp_dir(STAGE, key)
    for rel, text in files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(text)
    return tmp, DoneRecord(stage=STAGE, key=key, fingerprint=fingerprint, digest=digest_dir(tmp), seed_entropy=[1])


def _files(unit: Path) -> dict[str, str]:
    return {p.relative_to(unit).as_posix(): p.read_text() for p in sorted(unit.rglob("*")) if p.is_file()}


UNIT = {"a.json": '{"value": 1}', "numbers/values.txt": "1 2 3"}


def test_a_unit_is_invisible_until_committed_and_a_second_attempt_is_a_duplicate(store):
    tmp, rec = _attempt(store, "u000", UNIT)
    assert store.read_done(STAGE, "u000") is None and store.committed_keys(STAGE) == []
    assert not store.has_unit(STAGE, "u000", rec)
    with pytest.raises(NotCommitted):
        store.verify_unit(STAGE, "u000")
    assert store.commit(tmp, rec) == "committed"
    assert not tmp.exists()  # the attempt's private directory is consumed
    done = store.read_done(STAGE, "u000")
    assert done is not None and (done.fingerprint, done.digest) == ("fp1", rec.digest)
    assert store.committed_keys(STAGE) == ["u000"] and store.has_unit(STAGE, "u000", done)
    assert _files(store.unit_dir(STAGE, "u000")) == UNIT
    store.verify_unit(STAGE, "u000")
    # Another attempt with the same data (a retry of a task that had finished) changes nothing.
    tmp2, rec2 = _attempt(store, "u000", UNIT)
    assert store.commit(tmp2, rec2) == "duplicate" and not tmp2.exists()
    assert store.read_done(STAGE, "u000").digest == rec.digest
    # Other data under the same fingerprint: the stage is not deterministic; nothing is overwritten.
    tmp3, rec3 = _attempt(store, "u000", {"a.json": '{"value": 2}'})
    with pytest.raises(NonDeterministicUnit) as err:
        store.commit(tmp3, rec3)
    assert (err.value.committed, err.value.attempted) == (rec.digest, rec3.digest)
    assert store.read_done(STAGE, "u000").digest == rec.digest
    store.verify_unit(STAGE, "u000")
    # A new fingerprint (the configuration changed) replaces the unit.
    tmp4, rec4 = _attempt(store, "u000", {"a.json": '{"value": 3}'}, fingerprint="fp2")
    assert store.commit(tmp4, rec4) == "committed"
    assert store.committed_keys(STAGE, {"u000": "fp2"}) == ["u000"] and store.committed_keys(STAGE, {"u000": "fp1"}) == []
    store.clean_tmp(STAGE)  # the replaced attempt is garbage; the committed one stays
    assert _files(store.unit_dir(STAGE, "u000")) == {"a.json": '{"value": 3}'}
    store.verify_unit(STAGE, "u000")


def test_concurrent_attempts_of_one_unit_leave_one_whole_unit(store):
    attempts = [_attempt(store, "u001", UNIT) for _ in range(4)]
    statuses: list[str] = []
    barrier = threading.Barrier(len(attempts))

    def commit(tmp: Path, rec: DoneRecord) -> None:
        barrier.wait()
        statuses.append(store.commit(tmp, rec))

    threads = [threading.Thread(target=commit, args=a) for a in attempts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(statuses) == 4 and set(statuses) <= {"committed", "duplicate"} and "committed" in statuses
    if isinstance(store, ObjectStore):  # the conditional create lets exactly one attempt win
        assert statuses.count("committed") == 1
    store.clean_tmp(STAGE)
    store.verify_unit(STAGE, "u001")
    assert _files(store.unit_dir(STAGE, "u001")) == UNIT


def test_done_and_failure_records_and_listings(store):
    assert not store.exists() and store.done_stages() == [] and store.stages_with_records() == []
    assert store.list_names("_homegrasp/done/nothing") == [] and store.failures(STAGE) == {}
    for key in ("u002", "u000"):
        store.commit(*_attempt(store, key, {"k.txt": key}))
    fail = FailureRecord(stage="toy.sums", key="u009", fingerprint="fp1", kind="rejected", exception_type="UnitRejected",
                         message="bad input", attempts=1)
    store.write_failure(fail)
    assert store.exists()
    assert store.done_stages() == [STAGE] and store.stages_with_records() == [STAGE, "toy.sums"]
    assert store.list_names(f"_homegrasp/done/{STAGE}") == ["u000", "u002"]
    assert sorted(store.done_records(STAGE)) == ["u000", "u002"]
    assert store.failures("toy.sums") == {"u009": fail}
    store.clear_failure("toy.sums", "u009")
    assert store.failures("toy.sums") == {}
    store.clear_failure("toy.sums", "u009")  # clearing an absent record is a no-op
    # Metadata files: written whole, listed without their suffix, hidden names left out.
    store.write_json("_homegrasp/extra/one.json", {"b": 2, "a": 1})
    store.write_json("_homegrasp/extra/.hidden.json", {})
    assert json.loads(store.read_text("_homegrasp/extra/one.json")) == {"a": 1, "b": 2}
    assert store.read_text("_homegrasp/extra/absent.json") is None
    assert store.list_names("_homegrasp/extra") == ["one"]
    # A corrupted done record counts as not committed (``homegrasp check`` reports it).
    _raw_write(store.location(f"_homegrasp/done/{STAGE}/u002.json"), b"{not json")
    assert store.read_done(STAGE, "u002") is None and store.committed_keys(STAGE) == ["u000"]
    # The dataset digest hashes (stage, key, fingerprint, digest) of the readable records.
    rec = store.read_done(STAGE, "u000")
    expected = hashlib.sha256(f"{STAGE}\0u000\0{rec.fingerprint}\0{rec.digest}\n".encode()).hexdigest()
    assert store.dataset_digest() == (expected, 1)
    for bad in ("", ".hidden", "a/b", "sp ace"):
        with pytest.raises(InvalidKey):
            store.new_tmp_dir(STAGE, bad)


def test_a_corrupted_unit_raises_unit_corrupt(store, tmp_path):
    store.commit(*_attempt(store, "u003", UNIT))
    _raw_write(store.unit_url(STAGE, "u003") + "/a.json", b'{"value": 9}')
    with pytest.raises(UnitCorrupt) as err:
        store.verify_unit(STAGE, "u003")
    assert err.value.path == store.unit_url(STAGE, "u003") and err.value.reason.startswith("digest mismatch: record ")
    if isinstance(store, ObjectStore):  # readers never get an unverified local copy
        with pytest.raises(UnitCorrupt):
            store.unit_dir(STAGE, "u003")
    (copy,) = store.unit_copies(STAGE, ["u003"], 2**20)
    if isinstance(store, ObjectStore):  # a copy that does not match is an error, never handed out
        assert copy.path is None and (copy.error.path, copy.error.reason) == (err.value.path, err.value.reason)
    else:  # a local unit is read in place; the reader verifies it
        assert copy.path == store.unit_dir(STAGE, "u003") and not copy.verified and copy.error is None


def test_unit_copies_stream_a_root_with_bounded_local_disk(store):
    """``unit_copies`` (what ``check`` reads a root through) hands out every unit with its record;
    an object store holds one batch of local copies at a time, verified, removed once consumed."""
    sizes = {}
    for i in range(6):
        key = f"u{i:03d}"
        files = {"a.json": "x" * (1000 + 300 * i), "sub/b.json": key}
        store.commit(*_attempt(store, key, files))
        sizes[key] = sum(len(t) for t in files.values())
    store.write_json(f"_homegrasp/done/{STAGE}/u099.json", {"not": "a record"})
    keys = [*sizes, "u099", "u100"]
    seen, held = [], []
    for copy in store.unit_copies(STAGE, keys, window_bytes=2500):  # about two units per batch
        for earlier in held if isinstance(store, ObjectStore) and copy.path is not None else []:
            if earlier.path.parent != copy.path.parent:
                assert not earlier.path.exists()  # the previous batch is gone before the next one arrives
        seen.append(copy.key)
        if copy.key in sizes:
            assert copy.error is None and copy.path is not None
            assert (copy.path / "sub" / "b.json").read_text() == copy.key
            assert DoneRecord.model_validate_json(copy.record_text).key == copy.key
            assert copy.local_bytes <= (2 * max(sizes.values()) + 2500 if isinstance(store, ObjectStore) else 0)
            held.append(copy)
        elif copy.key == "u099":
            assert copy.record_text is not None and copy.path is None  # unparsable record: nothing to hand out
        else:
            assert copy.record_text is None
    assert seen == keys
    if isinstance(store, ObjectStore):
        assert max(c.local_bytes for c in held) < sum(sizes.values())  # never the whole root at once
        assert all(not c.path.exists() for c in held)


def test_the_lock_admits_one_live_writer_and_a_stale_lock_is_taken_over(store):
    lock = store.lock("run-a", stale_after_s=60, heartbeat_s=0.1)
    lock.acquire()
    with pytest.raises(LockHeld) as err:
        store.lock("run-b").acquire()
    assert err.value.holder is not None and err.value.holder.run_id == "run-a"
    time.sleep(0.4)  # heartbeats rewrite the lock record
    first = json.loads(store.read_text(lock.rel))
    assert first["run_id"] == "run-a" and first["heartbeat"] > first["started"]
    lock.release()
    assert store.read_text(lock.rel) is None
    if isinstance(store, ObjectStore):  # a generation per lock; released: none left
        assert store.list_names("_homegrasp/lock") == []
    # A lock whose owner stopped beating (another host: its pid cannot be probed) is stale.
    old = store.lock("run-old", stale_after_s=0.5, heartbeat_s=60)
    old.acquire()
    store.write_json(old.rel, {"run_id": "run-old", "host": "elsewhere", "pid": 1, "started": 0.0,
                               "heartbeat": time.time() - 10})
    taker = store.lock("run-new", stale_after_s=0.5, heartbeat_s=60)
    taker.acquire()
    assert taker.took_over_from is not None and taker.took_over_from.run_id == "run-old"
    if isinstance(store, ObjectStore):  # taken over by creating generation 2; generation 1 deleted
        assert store.list_names("_homegrasp/lock") == ["000000000002"]
    old.release()  # the old owner lost the lock: its release must not delete the new one
    assert json.loads(store.read_text(taker.rel))["run_id"] == "run-new"
    with pytest.raises(LockHeld, match="run-new"):
        store.lock("run-c", stale_after_s=60).acquire()
    taker.release()
    # A lock left by a dead process on this host is stale at once.
    dead = subprocess.Popen(["true"])
    dead.wait()
    gone = store.lock("run-dead", stale_after_s=60, heartbeat_s=60)
    gone.acquire()
    store.write_json(gone.rel, {"run_id": "run-dead", "host": os.uname().nodename, "pid": dead.pid, "started": 0.0,
                                "heartbeat": time.time()})
    heir = store.lock("run-heir", stale_after_s=60, heartbeat_s=60)
    heir.acquire()
    assert heir.took_over_from is not None and heir.took_over_from.run_id == "run-dead"
    heir.release()
    gone.release()  # its heartbeat thread stops (the lock was taken over: nothing deleted)


def test_contenders_for_a_stale_lock_cannot_both_win(store):
    stale = store.lock("run-stale", stale_after_s=0.5, heartbeat_s=60)
    stale.acquire()
    store.write_json(stale.rel, {"run_id": "run-stale", "host": "elsewhere", "pid": 1, "started": 0.0,
                                 "heartbeat": time.time() - 100})
    locks = [store.lock(f"run-{i}", stale_after_s=30, heartbeat_s=60) for i in range(4)]
    won: list[str] = []
    refused: list[LockHeld] = []
    barrier = threading.Barrier(len(locks))

    def contend(lock) -> None:
        barrier.wait()
        try:
            lock.acquire()
            won.append(lock.run_id)
        except LockHeld as exc:
            refused.append(exc)

    threads = [threading.Thread(target=contend, args=(lk,)) for lk in locks]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(won) == 1 and len(refused) == 3, (won, refused)
    assert all(e.holder is None or e.holder.run_id in (won[0], "run-stale") for e in refused)
    winner = next(lk for lk in locks if lk.run_id == won[0])
    with pytest.raises(LockHeld, match=won[0]):
        store.lock("run-late", stale_after_s=30).acquire()
    winner.release()
    stale.release()


def test_a_failing_heartbeat_is_recorded_and_the_lock_keeps_beating(tmp_path):
    """A store that stops answering (here its writes raise what s3fs lets through from botocore,
    not an OSError) must not kill the heartbeat thread: each failure is counted with its reason,
    and the beats resume when the store answers again."""
    from homegrasp.pipeline.store.lock import FileLock

    store = open_store(tmp_path / "r")
    store.meta.mkdir(parents=True, exist_ok=True)

    class Flaky:
        down = False

        def __getattr__(self, name):
            return getattr(store, name)

        def write_json(self, rel, payload):
            if self.down:
                raise RuntimeError("Could not connect to the endpoint URL")
            store.write_json(rel, payload)

    files = Flaky()
    lock = FileLock(files, store.root, "run-flaky", stale_after_s=60, heartbeat_s=0.05)
    lock.acquire()
    files.down = True
    time.sleep(0.3)
    assert lock._thread is not None and lock._thread.is_alive()
    assert lock.beat_errors >= 2 and lock.last_beat_error == "RuntimeError: Could not connect to the endpoint URL"
    files.down = False
    before = json.loads(store.read_text(lock.rel))["heartbeat"]
    time.sleep(0.3)
    assert json.loads(store.read_text(lock.rel))["heartbeat"] > before
    lock.release()
    assert store.read_text(lock.rel) is None


def test_open_store_picks_the_backend(tmp_path):
    assert isinstance(open_store(tmp_path / "r"), LocalStore)
    assert isinstance(open_store(f"file://{tmp_path}/r"), LocalStore)
    assert isinstance(open_store("memory://b/r"), ObjectStore)
    assert open_store(tmp_path / "r").shared_url == str((tmp_path / "r").resolve())


def test_the_done_index_is_the_records_and_an_object_store_fetches_only_changed_ones(store, request):
    """``done_index`` (what the planner, status and digest read) equals the done records; after the
    writer saved it, an S3 root fetches only the records whose ETag changed: a record rewritten
    for another fingerprint and a new unit, nothing else."""
    for i in range(4):
        store.commit(*_attempt(store, f"u{i:03d}", {"a.json": str(i)}))
    expected = {k: DoneEntry(r.fingerprint, r.digest, r.duration_s) for k, r in store.done_records(STAGE).items()}
    assert store.done_index(STAGE) == expected and len(expected) == 4
    store.save_done_index(STAGE)
    rec = store.read_done(STAGE, "u001")
    store.write_json(done_relpath(STAGE, "u001"), rec.model_copy(update={"fingerprint": "fp2"}).model_dump(mode="json"))
    store.commit(*_attempt(store, "u004", {"a.json": "4"}))
    again = store.done_index(STAGE)
    assert again["u001"].fingerprint == "fp2" and set(again) == {*expected, "u004"}
    assert again == {k: DoneEntry(r.fingerprint, r.digest, r.duration_s) for k, r in store.done_records(STAGE).items()}
    if request.node.callspec.params["store"] == "s3":
        assert store.records_fetched == 2
