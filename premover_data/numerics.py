"""The numeric floor: which instructions each numeric library may use, pinned at process start, so the same inputs
give the same bytes on any x86-64 CPU with AVX2 and FMA (Intel Haswell and later, AMD Zen and later), AVX-512
machines included.

The libraries below choose their kernels at run time from the CPU they find, and a kernel of another instruction
set rounds otherwise (shown on one machine by forcing each library's dispatch: a change of bytes when the forced
value changes is the evidence; docs/ci-and-determinism.md, "Same bytes on any x86-64 CPU", has the measurements):
- OpenBLAS, numpy's and scipy's copies (robosuite's `np.dot`, the controllers' `np.linalg` through numba): Haswell
  kernels on AVX2 CPUs, SkylakeX ones on AVX-512 CPUs, Sandybridge's below; `OPENBLAS_CORETYPE` pins them.
- numpy's own loops (`NPY_DISABLE_CPU_FEATURES`: its AVX-512 paths off).
- torch's MKL (`MKL_CBWR`, conditional numerical reproducibility at its AVX2 branch), torch's own vectorised
  kernels (`ATEN_CPU_CAPABILITY`) and its oneDNN (`ONEDNN_MAX_CPU_ISA`).
- Mesa's llvmpipe, which renders the cameras (`LP_NATIVE_VECTOR_WIDTH`: 256-bit vectors, AVX2's), and numba's JIT
  (`NUMBA_CPU_NAME`: code for Haswell whatever the host).

Each variable is read once, when its library loads, so `pin()` runs when `premover_data` is imported, before any of
them; the environment carries it into every process a stage starts (local workers, VLA-Arena's simulator, and Ray's
actors through their runtime environment: executors/ray.py). A library loaded before the pin (numpy imported by a
notebook before premover_data) is named in meta/run.json. What the floor cannot pin: glibc's maths (the same
variant on every AVX2 and FMA CPU, so a pin of glibc's version, recorded), and GPUs (CUDA kernels round as each GPU
generation does: the floor is about CPUs). `PREMOVER_NUMERIC_FLOOR=native` leaves every library its own choice
(recorded, and the outputs then promise nothing across CPUs).
"""

from __future__ import annotations

import functools
import os
import sys

# variable -> the floor's value
FLOOR = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL "
                                "AVX512_SPR",
    "MKL_CBWR": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "LP_NATIVE_VECTOR_WIDTH": "256",
    "NUMBA_CPU_NAME": "haswell",
}
SWITCH = "PREMOVER_NUMERIC_FLOOR"  # "native": no floor
NEEDS = ("avx2", "fma")  # the CPU flags the floor's kernels use
LIBRARIES = ("numpy", "scipy", "torch", "numba", "mujoco")  # modules a variable must be set before
# the packages whose versions decide the numbers (their wheels carry OpenBLAS, MKL, oneDNN), as meta/info.json
# records them
PACKAGES = ("numpy", "scipy", "torch", "numba", "llvmlite", "mujoco", "robosuite", "pyarrow",
            "pillow", "opencv-python-headless", "h5py", "lerobot", "transformers", "av")
MESA = "libgl1-mesa-dri"  # Debian's package of llvmpipe

_loaded_before: tuple[str, ...] = ()  # the libraries already imported when pin() ran


def _cpuinfo(field: str) -> str | None:
    """The first value of a field of /proc/cpuinfo (None off Linux)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.split(":", 1)[0].strip() == field),
                        None)
    except OSError:
        return None


def cpu_flags() -> set[str]:
    return set((_cpuinfo("flags") or "").split())


def active() -> bool:
    """Whether this process pins the floor: not switched off, and a CPU with the instructions its kernels need (an
    older CPU keeps its libraries' own choices: Haswell's kernels would not run there)."""
    if os.environ.get(SWITCH, "") == "native":
        return False
    flags = cpu_flags()
    return not flags or all(f in flags for f in NEEDS)  # no /proc/cpuinfo: not Linux, trust the setting


def pin() -> None:
    """Set the floor's variables for this process and every process it starts (before the libraries load)."""
    global _loaded_before
    _loaded_before = tuple(name for name in LIBRARIES if name in sys.modules)
    if active():
        os.environ.update(FLOOR)


def environment() -> dict[str, str]:
    """The variables a process on another node needs (a Ray actor's runtime environment): the floor, or the switch
    that turned it off."""
    return dict(FLOOR) if active() else {SWITCH: os.environ.get(SWITCH, "native")}


def record() -> dict:
    """What every output's meta/info.json records of the numbers' floor: the pinned variables (or none) and the
    versions of the packages, glibc and Mesa that compute them: the same on every CPU with AVX2 and FMA."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            continue
    versions["glibc"] = platform.libc_ver()[1] or None
    versions["mesa"] = debian_version(MESA)
    return {"floor": dict(FLOOR) if active() else None, "versions": versions}


@functools.cache
def debian_version(package: str) -> str | None:
    """A Debian package's installed version (dpkg's status file), None where there is none."""
    try:
        with open("/var/lib/dpkg/status", encoding="utf-8") as f:
            stanzas = f.read().split("\n\n")
    except OSError:
        return None
    for stanza in stanzas:
        fields = dict(line.split(": ", 1) for line in stanza.splitlines() if ": " in line and not line[0].isspace())
        if fields.get("Package") == package and "installed" in fields.get("Status", ""):
            return fields.get("Version")
    return None


def observed() -> dict:
    """This run's facts of the machine (meta/run.json, outside the hashes): the CPU, the kernels each loaded OpenBLAS
    chose, and the libraries that loaded before the floor was pinned."""
    from threadpoolctl import threadpool_info

    blas = sorted({f"{i.get('version')}: {i.get('architecture')}" for i in threadpool_info()
                   if i.get("internal_api") == "openblas"})
    return {"cpu": _cpuinfo("model name"), "avx512": any(f.startswith("avx512") for f in cpu_flags()),
            "openblas": blas, "loaded_before_the_floor": list(_loaded_before), "floor": active()}

