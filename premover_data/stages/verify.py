"""`verify`: a manifest's files checked where they lie, and the manifest of those present written for the real
pipelines to replay (manifest.py holds the format and the checks)."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from premover_data.errors import ManifestError
from premover_data.manifest import FileCheck, is_manifest, load_manifest, present_manifest, verify_manifest
from premover_data.stages.outputs import check_file_out


def verify(manifest_path: Path, out: Path | None = None, root: Path | None = None) -> list[FileCheck]:
    """Check a manifest's files (under `root` when given, else its own root); never rewrites it. With `out`, write
    there the manifest of the files present and good, each pinned: a user's subset of a benchmark."""
    manifest = load_manifest(manifest_path)
    if root is not None:
        manifest = replace(manifest, root=os.path.relpath(root, manifest.source.parent))
    if out is None:
        return verify_manifest(manifest, pin=False)[1]
    if Path(out).resolve() == Path(manifest_path).resolve():
        raise ManifestError(f"--out {out}: the manifest checked; write the files present to another file")
    check_file_out(Path(out), "manifest", is_manifest)
    present, checks = present_manifest(manifest, Path(out))
    if not present.files:
        raise ManifestError(f"{manifest_path}: none of its {len(manifest.files)} files is under "
                            f"{manifest.root_dir} (e.g. {manifest.files[0].path if manifest.files else 'none listed'})"
                            f": put the downloaded files there, or name their folder with --root")
    present.save()
    return checks
