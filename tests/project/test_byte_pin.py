"""The bytes of a small synthetic build are pinned: a refactor must leave every output identical.

A change that alters output bytes on purpose updates PINNED in its own commit and says why. The
pin covers build.json, every manifest, samples.jsonl and shard of one hand-made drive built at two
scales and two TTEs (jpg + png, and the npy/png pair at one scale), so both codecs and the shared
crops/flow across TTEs are covered.

A second pin covers lctrain: a one-epoch `lctrain fit` of a small disjoint net on one of those
datasets (deterministic CPU, one thread) gives pinned checkpoints, metrics and report, and
`lctrain predict` of that checkpoint over both drives a pinned prediction table, predict.json and
MCAP files. JSON records are pinned with their version fields masked (``versions``,
``lcprep_version``), and the prediction table by its decoded schema and values (a parquet file
names the pyarrow that wrote it and follows that version's page layout), so a library upgrade does
not count as a change; every other file is pinned byte for byte.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from minidrive import write_mini_drive

pytestmark = pytest.mark.slow


def _digests(out: Path) -> dict[str, str]:
    return {
        p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }


def _build(tmp_path: Path, **overrides) -> dict[str, str]:
    from lcprep.build import build
    from lcprep.config import BuildConfig

    src = tmp_path / "src"
    if not src.exists():
        write_mini_drive(src, 1, 1, n_frames=60, width=160, height=100, seed=3)
        write_mini_drive(src, 2, 1, n_frames=60, width=160, height=100, seed=4)
    cfg = BuildConfig(horizon=6, nlc_stride=8, size=32, min_shards=2, val_fraction=0.5, **overrides)
    out = tmp_path / ("out-" + "-".join(f"{k}" for k in sorted(overrides)))
    build([src], out, cfg, workers=1)
    return _digests(out)


PINNED: dict[str, dict[str, str]] = {
    "jpg": {
        "build.json": "d45270660d831126ed51e4c436b12385f9eacf7bfebf6f8bbaf508461710571d",
        "roi-x1/tte-0/manifest.json": "266b69d1db1891f813610d054e49f86c4dc70a05b2b787961b266b5d1928c3d2",
        "roi-x1/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x1/tte-0/train-000000.tar": "e1379931711fe2acf53082d006562a491276b8ce8294e54f5de852614c041a24",
        "roi-x1/tte-0/train-000001.tar": "8a6128e71f605dadb7a62472b2f2f2869d2eec53210879645db4d95443e8c8ba",
        "roi-x1/tte-0/val-000000.tar": "c7eb37ec5112da71a2c120eb6f5f63fce743a86aa90ee3b1fe6cffb79670a5aa",
        "roi-x1/tte-0/val-000001.tar": "5dea430cae2c528742c7e48bd8e20710d8fd0fe68587f84577618ada5250afb9",
        "roi-x1/tte-10/manifest.json": "379cc51b56a56185fd8425a6cd261e674f6cfd650b5d637d421c3436d55ac7cd",
        "roi-x1/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x1/tte-10/train-000000.tar": "d9c30be310271db152a6ecf60b8d0c7194409e5beef65441d6e63f021ac14602",
        "roi-x1/tte-10/train-000001.tar": "18632abc590bc0b64d1a066fef48c2bd4a95bbd47328b80ebdf2879732b15001",
        "roi-x1/tte-10/val-000000.tar": "3e238e256b33b92ed8f198f732b9c4a5d768fc9bfa102bba196ab0e4f459f7e1",
        "roi-x1/tte-10/val-000001.tar": "f9844a3b944d6b7abd77bccb4990f3ec2fb3656b67f4da14175aa4a77aa8e155",
        "roi-x3/tte-0/manifest.json": "791b81a03b730455f5ae3060bb16befd3379f497407cc2f1d015b60e83eff60c",
        "roi-x3/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x3/tte-0/train-000000.tar": "37f8678d41ac0d3e7664ba3ac84c0e1d1993bfba835fb6c0261eadd8c59bb008",
        "roi-x3/tte-0/train-000001.tar": "6a2be8d584a2f49961505db4246caed6b42b4e8026ee55ebaeb9aca6985fd2c0",
        "roi-x3/tte-0/val-000000.tar": "2d98dbb83c421a513840871bacb52b77807662eb7bc647cd9d464050f28d357b",
        "roi-x3/tte-0/val-000001.tar": "a7deb1edfcc8e0735a71ec70ef7e1e156a701fc56b79f624a8717ec40e003783",
        "roi-x3/tte-10/manifest.json": "0b540b225a82d4213327a970789501cc33c81627a8c4692b8ee35467ce9d377c",
        "roi-x3/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x3/tte-10/train-000000.tar": "ff2d32e5e01cdad3b664781ff5501d714ad402693affc8ba9dc544a1e242550b",
        "roi-x3/tte-10/train-000001.tar": "f79ffd1c334d7770d84db3cf4f4ae7c25744dcc3d08e191f208d88eff21c4cba",
        "roi-x3/tte-10/val-000000.tar": "d6b88a210ad93fb723d03f0a1e02be5cce19bcd0029110f55cabe7501594458b",
        "roi-x3/tte-10/val-000001.tar": "7333eedd4f07917f20fb80cf378c9b1a9a439365d4b7a430b679b7b06058a755",
    },
    "npy": {
        "build.json": "65ee952237117af45ef1637bed791de85a944dc4521ece0afb8d0334004e99af",
        "roi-x2/tte-5/manifest.json": "dddf931b3031b196bd3519b86db0d7956080810a5ed2e5a8a387894597e25c70",
        "roi-x2/tte-5/samples.jsonl": "1e49b62af46e11665091ff912381540f7af01310fc56a88b23c6511996e1ed5c",
        "roi-x2/tte-5/train-000000.tar": "e17d15394c9ddaf27667d99e942a3e3f7e06e1d93558a8da97efc4aa288b7fbd",
        "roi-x2/tte-5/train-000001.tar": "48a8f45f5c8bbf8f98e3ece10f8af7bb4cdba261af2b7d391e09e81f0e7f75a5",
        "roi-x2/tte-5/val-000000.tar": "53601e79e1f09e98627becbf0e6c2c11e37f4b461082d88b3f5eba07bf11de57",
        "roi-x2/tte-5/val-000001.tar": "fe697fe26f25c1618d5ecd76ec6cfc5f22e45163400d9cde8d59a81596b1caa8",
    },
}


def test_build_bytes_are_pinned(tmp_path):
    got = {
        "jpg": _build(tmp_path, scales=(1, 3), ttes=(0, 10)),
        "npy": _build(tmp_path, scales=(2,), ttes=(5,), rgb_codec="npy", flow_codec="npy"),
    }
    for run, files in PINNED.items():
        assert sorted(got[run]) == sorted(files), f"{run}: files differ"
        changed = [name for name in files if got[run][name] != files[name]]
        assert changed == [], f"{run}: bytes changed in {changed}"


def _masked(value):
    if isinstance(value, dict):
        return {k: "<masked>" if k in ("versions", "lcprep_version") else _masked(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_masked(v) for v in value]
    return value


def _record_digest(p: Path) -> str:
    """sha256 of a JSON (or JSON lines) record with its version fields masked."""
    lines = p.read_text().splitlines() if p.suffix == ".jsonl" else [p.read_text()]
    text = "\n".join(json.dumps(_masked(json.loads(x)), sort_keys=True) for x in lines if x.strip())
    return hashlib.sha256(text.encode()).hexdigest()


def _table_digest(p: Path) -> str:
    """sha256 of a parquet table's column names, types and values, not of the file's bytes."""
    import pyarrow.parquet as pq

    h = hashlib.sha256()
    table = pq.read_table(p)
    for name, column in zip(table.column_names, table.columns, strict=True):
        h.update(f"{name}:{column.type}\n".encode())
        values = column.to_numpy(zero_copy_only=False)
        h.update("\0".join(values).encode() if column.type == "string" else values.tobytes())
    return h.hexdigest()


PINNED_LCTRAIN: dict[str, str] = {
    "run/best.pt": "27f65488dc49be67d9e8bae0051d0571568d10dfef112ca6ae4fc071ed88155e",
    "run/last.pt": "27f65488dc49be67d9e8bae0051d0571568d10dfef112ca6ae4fc071ed88155e",
    "run/metrics.jsonl": "96dec3be8b36dfc926b079cf9897909bb0d990e19af450cd3440d58bf67e84a9",
    "run/report.json": "fab0d7121fc656f17cba5e07a9569bb30f82cf8684024942c43e39ae5f6ae495",
    # issue 21: not_predicted, decoder_errors
    "pred/predict.json": "b772c4590e7cf4253fc21959de9aadd8cfca97093d6af5376aa5911c5393d220",
    "pred/predictions.parquet": "78e862b4ef56727b2d67ce4daeb13109b24be6c1e40dae3daf6ff97ce7dcdd69",
    "pred/r1d1.mcap": "3bfa4976a225397d2b28e2d1ea638e179f5b6d27416bd213bdd97a4faadabbdd",
    "pred/r2d1.mcap": "0e49849b0856febcaa09054e4736272326e12535ebdb69e997902526a40c99a9",
}


def test_fit_and_predict_bytes_are_pinned(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    pytest.importorskip("pyarrow")
    from lcprep.build import build
    from lcprep.config import BuildConfig
    from lctrain.cli import main

    # Relative paths throughout: a run records the dataset and out paths it was given.
    monkeypatch.chdir(tmp_path)
    write_mini_drive(Path("src"), 1, 1, n_frames=60, width=160, height=100, seed=3)
    write_mini_drive(Path("src"), 2, 1, n_frames=60, width=160, height=100, seed=4)
    cfg = BuildConfig(horizon=6, nlc_stride=8, size=64, min_shards=2, val_fraction=0.5, scales=(1,), ttes=(0,))
    build([Path("src")], Path("out"), cfg, workers=1)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for argv in (
            ["fit", "out/roi-x1/tte-0", "--model", "disjoint", "--horizon", "6", "--epochs", "1", "--width",
             "0.125", "--flow-fields", "5", "--batch-size", "4", "--workers", "0", "--device", "cpu", "--quiet",
             "--out", "run"],
            ["predict", "run/best.pt", "src", "--out", "pred", "--workers", "1", "--threads", "1", "--device", "cpu",
             "--quiet"],
        ):
            try:
                main(argv)
            except SystemExit as exc:
                assert not exc.code, f"lctrain {argv[0]} exited {exc.code}"
    finally:
        torch.set_num_threads(threads)
    got = {
        p.as_posix(): (_record_digest(p) if p.suffix in (".json", ".jsonl")
                       else _table_digest(p) if p.suffix == ".parquet"
                       else hashlib.sha256(p.read_bytes()).hexdigest())
        for folder in ("run", "pred")
        for p in sorted(Path(folder).rglob("*"))
        if p.is_file() and p.suffix != ".png"  # the PNGs carry matplotlib's rendering, not ours
    }
    assert sorted(got) == sorted(PINNED_LCTRAIN), "files differ"
    changed = [name for name in PINNED_LCTRAIN if got[name] != PINNED_LCTRAIN[name]]
    assert changed == [], f"bytes changed in {changed}: now {[got[name] for name in changed]}"
