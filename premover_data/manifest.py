"""Manifests (`manifests/*.yaml`): a pipeline's declared inputs, pinned by byte size and sha256, and its split rule.

    name: libero
    benchmark: libero
    root: data/libero            # folder the file paths are relative to (relative to the manifest)
    split:                       # demo index ranges, inclusive
      train: [0, 9]
      calibration: [10, 14]
      evaluation: [15, 49]
    files:
      - path: libero_spatial/pick_up_the_black_bowl_..._demo.hdf5
        suite: libero_spatial    # the path's folder, and its name without _demo.hdf5
        task: pick_up_the_black_bowl_...
        bytes: 123456            # the pin: size and sha256
        sha256: 0123...
        mtime_ns: 1700000000000000000   # when it was pinned: replay re-hashes a file whose size or mtime changed

The tracked manifests (manifests/) list a benchmark's files without pins: nobody publishes LIBERO's checksums.
`premover-data verify MANIFEST --out FILE` writes a user's manifest: the files of MANIFEST present under its root,
each pinned, with the same name and split rule; the real pipelines replay from that one.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import yaml

from premover_data.benchmarks import BENCHMARKS, benchmark
from premover_data.errors import ManifestError
from premover_data.io import sha256_file, write_text_atomic

SPLITS = ("train", "calibration", "evaluation")
LIBERO_SPLIT = BENCHMARKS["libero"].split
VLA_ARENA_SPLIT = BENCHMARKS["vla_arena"].split
UNASSIGNED = "unassigned"


def benchmark_split(name: str) -> dict[str, tuple[int, int]]:
    """A benchmark's own split rule, for inputs that come without a manifest."""
    return benchmark(name).split


def rule_text(rule: dict[str, tuple[int, int]]) -> str:
    """`train 0-9, calibration 10-14, evaluation 15-49`."""
    return ", ".join(f"{name} {first}-{last}" for name, (first, last) in rule.items())


def split_of(demo_index: int, rule: dict[str, tuple[int, int]]) -> str:
    """The split a demo index falls in under an inclusive-range rule; `unassigned` outside every range."""
    for name in SPLITS:
        if name in rule and rule[name][0] <= demo_index <= rule[name][1]:
            return name
    return UNASSIGNED


def parse_splits(entries) -> dict[str, int | None]:
    """`("train", "calibration", "evaluation:3")` -> {"train": None, "calibration": None, "evaluation": 3}: the splits
    to keep, each whole or its first N demos of each task (by demo index). Empty: every split, whole."""
    from premover_data.errors import ConfigError

    out: dict[str, int | None] = {}
    for entry in entries:
        name, _, count = str(entry).partition(":")
        if name not in SPLITS or (count and not (count.isdigit() and int(count) > 0)):
            raise ConfigError(f"--splits {entry!r}: expected one of {', '.join(SPLITS)}, optionally with :N (the "
                              f"first N demos of each task), e.g. train,calibration,evaluation:3")
        out[name] = int(count) if count else None
    return out


def select(items, splits: dict[str, int | None], key) -> list:
    """The items (demos, episodes) whose split `splits` keeps, in their order; `key(item)` -> (task, split, demo
    index). Of a split kept as :N, each task's first N by demo index."""
    items = list(items)
    if not splits:
        return items
    taken: dict[tuple[str, str], int] = {}
    keep = set()
    for item in sorted(items, key=lambda i: key(i)[2]):
        task, split, _ = key(item)
        if split in splits and (splits[split] is None or taken.get((task, split), 0) < splits[split]):
            taken[(task, split)] = taken.get((task, split), 0) + 1
            keep.add(id(item))
    return [item for item in items if id(item) in keep]


@dataclass(frozen=True)
class ManifestFile:
    path: str
    suite: str | None = None
    task: str | None = None
    bytes: int | None = None
    sha256: str | None = None
    mtime_ns: int | None = None  # the file's mtime when pinned


@dataclass(frozen=True)
class Manifest:
    name: str
    benchmark: str
    root: str
    split: dict[str, tuple[int, int]]
    files: tuple[ManifestFile, ...] = field(default_factory=tuple)
    source: Path | None = None  # where it was read from; paths resolve against its folder
    suite_names: str | None = None  # which generation's folder names the paths use (VLA-Arena: vla-arena-1.0.0)

    @property
    def root_dir(self) -> Path:
        base = self.source.parent if self.source else Path(".")
        return Path(os.path.normpath(base / self.root))  # as given: outputs record paths the same in any folder

    def file_paths(self) -> list[Path]:
        return [self.root_dir / f.path for f in self.files]

    def to_yaml(self) -> str:
        doc = {"name": self.name, "benchmark": self.benchmark, "root": self.root,
               **({"suite_names": self.suite_names} if self.suite_names else {}),
               "split": {k: list(v) for k, v in self.split.items()},
               "files": [{k: v for k, v in asdict(f).items() if v is not None} for f in self.files]}
        return yaml.safe_dump(doc, sort_keys=False)

    def save(self, path: str | Path | None = None) -> Path:
        target = Path(path or self.source)
        write_text_atomic(target, self.to_yaml())
        return target


def is_manifest(path: Path) -> bool:
    """Whether `path` holds a manifest this version reads (a file `verify --out` may replace)."""
    try:
        load_manifest(path)
    except ManifestError:
        return False
    return True


def load_manifest(path: str | Path) -> Manifest:
    path = Path(path)
    if path.is_dir():
        raise ManifestError(f"{path}: a folder, not a manifest (a YAML file: see manifests/)")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such manifest") from None
    except UnicodeDecodeError:
        raise ManifestError(f"{path}: not a text file, so not a manifest (a YAML file: see manifests/)") from None
    except yaml.YAMLError as exc:
        raise ManifestError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise ManifestError(f"{path}: expected a mapping at the top level")
    for key in ("name", "benchmark", "split", "files"):
        if key not in doc:
            raise ManifestError(f"{path}: missing key {key!r}")
    split = {}
    if not isinstance(doc["split"] or {}, dict) or not isinstance(doc["files"] or [], list):
        raise ManifestError(f"{path}: 'split' must be a mapping and 'files' a list")
    for name, bounds in (doc["split"] or {}).items():
        if name not in SPLITS or not (isinstance(bounds, list) and len(bounds) == 2
                                      and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)):
            raise ManifestError(f"{path}: split {name!r} must be one of {SPLITS} with [first, last] demo indices "
                                f"(integers), not {bounds!r}")
        split[name] = (bounds[0], bounds[1])
    files = []
    for entry in doc["files"] or []:
        if not isinstance(entry, dict) or "path" not in entry:
            raise ManifestError(f"{path}: every file entry needs a 'path'")
        for key in ("bytes", "mtime_ns"):
            if entry.get(key) is not None and not isinstance(entry[key], int):
                raise ManifestError(f"{path}: {entry['path']}: {key} must be an integer, not {entry[key]!r}")
        files.append(ManifestFile(str(entry["path"]), entry.get("suite"), entry.get("task"), entry.get("bytes"),
                                  entry.get("sha256"), entry.get("mtime_ns")))
    return Manifest(name=str(doc["name"]), benchmark=str(doc["benchmark"]), root=str(doc.get("root", ".")),
                    split=split, files=tuple(files), source=path,
                    suite_names=str(doc["suite_names"]) if doc.get("suite_names") else None)


GOOD = ("ok", "measured")


@dataclass(frozen=True)
class FileCheck:
    path: Path
    status: str  # ok (matches its pin) | measured (no pin: size and sha256 measured now) | missing | size-mismatch |
    # checksum-mismatch | bad-file (no demo file the readers accept)
    detail: str = ""


def verify_manifest(manifest: Manifest, pin: bool = True) -> tuple[Manifest, list[FileCheck]]:
    """Check every file against its recorded size and sha256; with `pin`, the manifest returned records both for
    the good files that had none."""
    checks: list[FileCheck] = []
    files: list[ManifestFile] = []
    for entry, path in zip(manifest.files, manifest.file_paths()):
        if not path.is_file():
            checks.append(FileCheck(path, "missing", "no such file"))
            files.append(entry)
            continue
        size = path.stat().st_size
        if entry.bytes is not None and size != entry.bytes:
            checks.append(FileCheck(path, "size-mismatch",
                                    f"{size} bytes, manifest says {entry.bytes} (truncated download?)"))
            files.append(entry)
            continue
        digest = sha256_file(path)
        if entry.sha256 is not None and digest != entry.sha256:
            checks.append(FileCheck(path, "checksum-mismatch", f"sha256 {digest[:12]}..., manifest says "
                                                               f"{entry.sha256[:12]}..."))
        elif entry.sha256 is None or entry.bytes is None:
            unreadable = first_pin_problem(path)
            if unreadable:
                checks.append(FileCheck(path, "bad-file", f"{unreadable}; not pinned"))
                files.append(entry)
                continue
            checks.append(FileCheck(path, "measured", f"{size} bytes, sha256 {digest[:12]}...; the manifest pins "
                                                      f"none"))
        else:
            checks.append(FileCheck(path, "ok"))
        files.append(replace(entry, bytes=size, sha256=digest, mtime_ns=path.stat().st_mtime_ns)
                     if pin and entry.sha256 is None else entry)
    return replace(manifest, files=tuple(files)), checks


def present_manifest(manifest: Manifest, out: Path) -> tuple[Manifest, list[FileCheck]]:
    """The manifest of the files of `manifest` present under its root and good, each pinned, with its suite and
    task, to be saved as `out` (its root relative to out's folder); and every file's check."""
    pinned, checks = verify_manifest(manifest)
    root = Path(os.path.relpath(manifest.root_dir, Path(out).parent)).as_posix()
    files = tuple(replace(f, suite=Path(f.path).parent.as_posix(), task=Path(f.path).name.removesuffix("_demo.hdf5"))
                  for f, check in zip(pinned.files, checks) if check.status in GOOD)
    return replace(pinned, root=root, files=files, source=Path(out)), checks


def first_pin_problem(path: Path) -> str | None:
    """Why a file must not be pinned: it is no demo file the readers accept (no readable demo), else None."""
    from premover_data.sources.read import read_demos

    demos, problems = read_demos(path, images=False)
    if demos:
        return None
    return problems[0].problem if problems else "no demo in the file"


def checked_input(entry: ManifestFile, path: Path) -> tuple[str | None, str | None]:
    """(sha256, None) of a manifest's file as it is now, or (None, why it is refused): size every time, sha256
    whenever the size or mtime differs from the pin (a replaced file keeps neither)."""
    if not path.is_file():
        return None, "no such file (listed in the manifest)"
    stat = path.stat()
    if entry.bytes is not None and stat.st_size != entry.bytes:
        return None, f"{stat.st_size} bytes, the manifest pins {entry.bytes}: re-download it, or re-pin with verify"
    if entry.sha256 is not None and entry.mtime_ns == stat.st_mtime_ns:
        return entry.sha256, None
    digest = sha256_file(path)
    if entry.sha256 is not None and digest != entry.sha256:
        return None, (f"sha256 {digest[:12]}..., the manifest pins {entry.sha256[:12]}...: the file changed since "
                      f"it was pinned")
    return digest, None


def manifest_inputs(manifest: Path | None, files: list[Path]) -> tuple[list[tuple[Path, str]], dict | None, list]:
    """A replay's inputs: (path, sha256) of each file (the manifest's, else those given), the manifest's split rule
    (None: each benchmark's own), and the manifest's files refused (missing, or changed since pinned) as problems."""
    from premover_data.errors import DemoProblem

    if manifest is None:
        return [(Path(p), sha256_file(p) if Path(p).is_file() else "missing") for p in files], None, []
    m = load_manifest(manifest)
    inputs, refused = [], []
    for path, entry in zip(m.file_paths(), m.files):
        digest, problem = checked_input(entry, path)
        if problem:
            refused.append(DemoProblem(path, None, problem))
        else:
            inputs.append((path, digest))
    return inputs, m.split, refused
