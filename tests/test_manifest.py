from pathlib import Path

import pytest
from typer.testing import CliRunner

from premover_data.cli.app import app
from premover_data.errors import ManifestError
from premover_data.manifest import (LIBERO_SPLIT, VLA_ARENA_SPLIT, Manifest, ManifestFile, load_manifest,
                                    split_of, verify_manifest)
from premover_data.sources import libero as libero_source

REPO = Path(__file__).resolve().parents[1]


def test_split_rules():
    assert [split_of(i, LIBERO_SPLIT) for i in (0, 9, 10, 14, 15, 49, 50)] == \
        ["train", "train", "calibration", "calibration", "evaluation", "evaluation", "unassigned"]
    assert [split_of(i, VLA_ARENA_SPLIT) for i in (7, 8, 9, 10)] == ["train", "unassigned", "unassigned",
                                                                     "calibration"]


def write_manifest(tmp_path, files):
    (tmp_path / "files").mkdir(exist_ok=True)
    for name, content in files.items():
        (tmp_path / "files" / name).write_bytes(content)
    m = Manifest("t", "libero", "files", LIBERO_SPLIT, tuple(ManifestFile(n) for n in files),
                 tmp_path / "m.yaml")
    m.save()
    return tmp_path / "m.yaml"


def test_verify_pins_then_catches_truncation_and_corruption(tmp_path):
    path = write_manifest(tmp_path, {"a_demo.hdf5": b"x" * 100, "b_demo.hdf5": b"y" * 50})
    _, checks = verify_manifest(load_manifest(path))
    assert [c.status for c in checks] == ["pinned", "pinned"]
    runner = CliRunner()
    first = runner.invoke(app, ["verify", str(path)])
    assert first.exit_code == 0 and "2 of 2 files good" in first.output
    pinned = load_manifest(path)
    assert [f.bytes for f in pinned.files] == [100, 50]
    assert pinned.files[0].sha256 == "09ecb6ebc8bcefc733f6f2ec44f791abeed6a99edf0cc31519637898aebd52d8"
    assert [c.status for c in verify_manifest(pinned)[1]] == ["ok", "ok"]

    (tmp_path / "files" / "a_demo.hdf5").write_bytes(b"x" * 60)  # truncated
    (tmp_path / "files" / "b_demo.hdf5").write_bytes(b"z" * 50)  # same size, other bytes
    checks = verify_manifest(load_manifest(path))[1]
    assert [c.status for c in checks] == ["size-mismatch", "checksum-mismatch"]
    assert checks[0].detail == "60 bytes, manifest says 100 (truncated download?)"
    result = runner.invoke(app, ["verify", str(path)])
    assert result.exit_code == 1 and "0 of 2 files good" in result.output
    (tmp_path / "files" / "b_demo.hdf5").unlink()
    assert verify_manifest(load_manifest(path))[1][1].status == "missing"


@pytest.mark.parametrize("text, message", [
    ("name: x\n", "missing key 'benchmark'"),
    ("[1, 2]", "expected a mapping"),
    ("name: x\nbenchmark: libero\nsplit: {train: [0]}\nfiles: []\n", "split 'train' must be"),
    ("name: x\nbenchmark: libero\nsplit: {}\nfiles: [{bytes: 3}]\n", "needs a 'path'"),
    ("a: [", "not valid YAML"),
])
def test_malformed_manifest(tmp_path, text, message):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(ManifestError, match=message.replace("[", r"\[")):
        load_manifest(path)


def test_shipped_manifests_cover_the_benchmarks():
    libero = load_manifest(REPO / "manifests" / "libero.yaml")
    assert libero.split == LIBERO_SPLIT
    expected = {f"{s}/{t}_demo.hdf5" for s in ("libero_spatial", "libero_object", "libero_goal", "libero_10")
                for t in libero_source.suite_tasks(s)}
    assert {f.path for f in libero.files} == expected and len(expected) == 40
    arena = load_manifest(REPO / "manifests" / "vla_arena.yaml")
    assert arena.split == VLA_ARENA_SPLIT and len(arena.files) == 55
    assert all("/level_1/" in f.path for f in arena.files)
