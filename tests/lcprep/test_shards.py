"""The packer: blobs, shard layout, deterministic tars, atomic writes, resume (lcprep.pipeline.pack)."""

from __future__ import annotations

import hashlib
import io
import os
import tarfile

import pytest

from lcprep.io.atomic import atomic_write, remove_temp_files
from lcprep.pipeline.blobs import BlobReader, BlobWriter, Entry
from lcprep.pipeline.pack import layout, order_key, pack, shard_count, write_tar


def entries(n: int, split: str = "train", nbytes: int = 10) -> list[Entry]:
    return [
        Entry("roi-x3/tte-20", f"r1d1-v{i // 10:06d}-en-f{i:06d}", split, i % 3, "u.bin", (("cls", 0, nbytes),))
        for i in range(n)
    ]


def test_shard_count_caps_and_reader_minimum():
    assert shard_count(0, 0, 256, 1 << 30, 8) == 0
    assert shard_count(5, 50, 256, 1 << 30, 8) == 1  # fewer samples than readers: one shard
    assert shard_count(100, 1000, 256, 1 << 30, 8) == 8  # enough for 8 readers
    assert shard_count(3000, 3000, 256, 1 << 30, 8) == 12  # sample cap
    assert shard_count(100, 10_000, 256, 1000, 8) == 10  # byte cap


def test_layout_is_seeded_mixed_even_and_independent_of_input_order():
    es = entries(100) + entries(30, "val")[:30]
    es = [e if e.split == "train" else Entry(e.dataset, e.key + "v", "val", 0, "u.bin", e.members) for e in es]
    a = layout(es, seed=0, max_samples=16, max_bytes=1 << 30, min_shards=4)
    b = layout(list(reversed(es)), seed=0, max_samples=16, max_bytes=1 << 30, min_shards=4)
    assert [(p.file, [e.key for e in p.entries]) for p in a] == [(p.file, [e.key for e in p.entries]) for p in b]
    train = [p for p in a if p.split == "train"]
    assert [p.file for p in train] == [f"train-{i:06d}.tar" for i in range(7)]
    sizes = [len(p.entries) for p in train]
    assert max(sizes) - min(sizes) <= 1 and sum(sizes) == 100
    order = [e.key for p in train for e in p.entries]
    assert order == sorted(order, key=lambda k: order_key(0, k)) and order != sorted(order)
    # One vehicle's consecutive windows do not sit together in one shard.
    first = train[0].entries
    assert len({e.key.split("-")[1] for e in first}) > len(first) // 3
    c = layout(es, seed=1, max_samples=16, max_bytes=1 << 30, min_shards=4)
    assert [e.key for e in c[0].entries] != [e.key for e in a[0].entries]


def test_layout_respects_byte_cap_with_uneven_samples():
    es = entries(20)
    es = [Entry(e.dataset, e.key, e.split, 0, "u.bin", (("cls", 0, 100 if i < 5 else 10),)) for i, e in enumerate(es)]
    plans = layout(es, seed=0, max_samples=100, max_bytes=120, min_shards=1)
    assert all(sum(e.nbytes for e in p.entries) <= 120 or len(p.entries) == 1 for p in plans)


def test_layout_rejects_duplicate_keys():
    with pytest.raises(ValueError, match="twice"):
        layout(entries(3) + entries(1), 0, 10, 1 << 20, 1)


def test_tar_is_deterministic_and_anonymous():
    samples = [("k1", [("json", b"{}"), ("cls", b"1")]), ("k0", [("cls", b"0")])]
    buf1, buf2 = io.BytesIO(), io.BytesIO()
    write_tar(buf1, samples)
    write_tar(buf2, samples)
    assert buf1.getvalue() == buf2.getvalue()
    with tarfile.open(fileobj=io.BytesIO(buf1.getvalue())) as tar:
        members = tar.getmembers()
    assert [m.name for m in members] == ["k1.cls", "k1.json", "k0.cls"]  # sample order kept, members sorted
    assert all(m.mtime == 0 and m.uid == 0 and m.gid == 0 and m.uname == "" and m.gname == "" for m in members)


def _tarfile_bytes(samples) -> bytes:
    """What the standard library writes for the same members (the reference of write_tar)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for key, members in samples:
            for member, data in sorted(members):
                info = tarfile.TarInfo(f"{key}.{member}")
                info.size, info.mtime, info.mode = len(data), 0, 0o444
                info.uid = info.gid = 0
                info.uname = info.gname = ""
                tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


@pytest.mark.parametrize("sizes", [[0], [1], [511, 512, 513], [10240 - 1024], [100_000, 3]])
def test_tar_bytes_equal_tarfiles_for_any_member_sizes(sizes):
    samples = [(f"k{i}", [("cls", b"1"), ("rgb.jpg", bytes(range(256)) * (n // 256) + b"x" * (n % 256))])
               for i, n in enumerate(sizes)]
    buf = io.BytesIO()
    assert write_tar(buf, samples) == len(samples)
    assert buf.getvalue() == _tarfile_bytes(samples)
    assert len(buf.getvalue()) % tarfile.RECORDSIZE == 0


def test_tar_long_names_use_the_ustar_prefix_like_tarfile():
    key = "d/" * 60 + "r1d1-v000001-en-f000100"  # a 143-character path: split into prefix + name
    samples = [(key, [("json", b"{}")]), ("\u00e9t\u00e9", [("cls", b"0")])]
    buf = io.BytesIO()
    write_tar(buf, samples)
    assert buf.getvalue() == _tarfile_bytes(samples)
    with pytest.raises(ValueError):
        write_tar(io.BytesIO(), [("x" * 200, [("cls", b"0")])])  # no ustar split can hold it
    with pytest.raises(ValueError):
        _tarfile_bytes([("x" * 200, [("cls", b"0")])])


def test_atomic_write_leaves_nothing_under_the_final_name_on_failure(tmp_path):
    target = tmp_path / "x.tar"

    def boom(f):
        f.write(b"half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []
    atomic_write(target, lambda f: f.write(b"whole"))
    assert target.read_bytes() == b"whole"


def test_atomic_write_never_touches_the_final_name_before_the_rename(tmp_path, monkeypatch):
    # An older file under the final name must hold its bytes while the new one is written, and
    # after a crash between the write and the rename: a helper that wrote straight to the final
    # name (and unlinked it on error) fails both checks.
    target = tmp_path / "x.tar"
    target.write_bytes(b"old")
    seen = []

    def write(f):
        f.write(b"new bytes")
        f.flush()
        seen.append(target.read_bytes())

    def crash(src, dst):
        raise OSError("killed between write and rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="between write and rename"):
        atomic_write(target, write)
    assert seen == [b"old"]
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.tar"]  # and no temp file left
    monkeypatch.undo()
    atomic_write(target, write)
    assert target.read_bytes() == b"new bytes" and seen == [b"old", b"old"]


def test_remove_temp_files(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / ".x.tar.123.tmp").write_bytes(b"")
    (tmp_path / "a" / "keep.tar").write_bytes(b"")
    assert remove_temp_files(tmp_path) == 1
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["keep.tar"]


def test_blob_roundtrip_pack_and_resume(tmp_path):
    units = tmp_path / "units"
    units.mkdir()
    got = []

    def write(f):
        w = BlobWriter(f, "u0.bin")
        for i in range(12):
            sample = {"__key__": f"r1d1-v000001-en-f{i:06d}", "cls": b"0", "json": b'{"i": %d}' % i}
            got.append(w.add("roi-x3/tte-20", "train" if i % 4 else "val", 0, sample))

    atomic_write(units / "u0.bin", write)
    reader = BlobReader(units)
    assert reader.members(got[3]) == [("cls", b"0"), ("json", b'{"i": 3}')]
    plans = layout(got, seed=0, max_samples=4, max_bytes=1 << 20, min_shards=2)
    out = tmp_path / "ds"
    infos, kept = pack(out, plans, reader)
    assert kept == 0 and sum(i.samples for i in infos) == 12
    for info in infos:
        assert hashlib.sha256((out / info.file).read_bytes()).hexdigest() == info.sha256
    names = []
    for info in infos:
        with tarfile.open(out / info.file) as tar:
            names += [m.name for m in tar.getmembers()]
    assert len(names) == 24
    before = {i.file: (out / i.file).stat().st_mtime_ns for i in infos}
    infos2, kept2 = pack(out, plans, reader, resume=True)
    assert kept2 == len(infos) and infos2 == infos
    assert {i.file: (out / i.file).stat().st_mtime_ns for i in infos} == before
    # A damaged shard is rewritten, not kept.
    (out / infos[0].file).write_bytes(b"garbage")
    infos3, kept3 = pack(out, plans, reader, resume=True)
    assert kept3 == len(infos) - 1 and infos3 == infos
    reader.close()


def test_blob_reader_keeps_a_bounded_number_of_files_open(tmp_path):
    entries_ = []
    for u in range(5):
        atomic_write(tmp_path / f"u{u}.bin", lambda f, u=u: entries_.append(
            BlobWriter(f, f"u{u}.bin").add("d", "train", 0, {"__key__": f"k{u}", "cls": str(u).encode()})))
    reader = BlobReader(tmp_path, max_open=2)
    for e in entries_ + entries_[::-1]:
        assert reader.members(e) == [("cls", e.key[1:].encode())]
        assert len(reader._open) <= 2
    reader.close()
