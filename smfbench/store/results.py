"""Parquet and JSON outputs: atomic writes, provenance, loading with clear errors."""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from smfbench import arithmetic
from smfbench.errors import ResultsError

if TYPE_CHECKING:  # pandas and pyarrow are imported where used: a worker needs neither
    import pandas as pd

PACKAGES = ("smfbench", "numpy", "scipy", "osqp", "qpsolvers", "pandas", "pyarrow", "joblib")
# columns that measure the machine, not the method: excluded from bit-for-bit comparisons
TIMING_COLUMNS = (
    "solve_ms_mean",
    "solve_ms_p95",
    "step_ms_mean",
    "estimator_ms_mean",
    "build_ms_mean",
    "qp_ms_mean",
    "step_us_mean",
    "safety_ms_mean",
)


def _atomic_write(path: Path, write) -> None:
    """Write through a temp file in the same folder, fsync, then rename over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_parquet(df: pd.DataFrame, path: Path, sort_by: list[str] | None = None) -> None:
    """Write a table atomically, rows sorted so that files diff cleanly."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if sort_by:
        df = df.sort_values(sort_by, kind="stable").reset_index(drop=True)
    table = pa.Table.from_pandas(df, preserve_index=False)
    _atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def write_json(data: dict, path: Path) -> None:
    """Write JSON atomically (sorted keys, indented)."""
    text = json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n"
    write_text_atomic(path, text)


def json_text(data: Any) -> str:
    """Compact JSON in the data's own key order (floats exact, NaN and infinities as
    Python's json writes them; numpy scalars and arrays as their Python values)."""
    return json.dumps(data, default=_json_default, separators=(",", ":"))


def write_text_atomic(path: Path, text: str) -> None:
    """Write a text file (UTF-8) atomically."""
    _atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "model_dump"):  # a pydantic model (e.g. a controller's SMF/UKF settings)
        return obj.model_dump(mode="json")
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_checksums(folder: Path, names) -> dict[str, str]:
    """{name: sha256} of the named files (paths relative to folder) that exist."""
    folder = Path(folder)
    return {n: sha256_file(folder / n) for n in names if (folder / n).is_file()}


def add_checksums(folder: Path, names) -> None:
    """Record the checksums of files written after a study's meta.json (e.g. plots) in it.

    A study written before checksums existed (no `files` in meta.json) is left as it is.
    """
    path = Path(folder) / "meta.json"
    meta = read_json(path)
    if not isinstance(meta.get("files"), dict):
        return
    meta["files"] = {**(meta.get("files") or {}), **file_checksums(folder, names)}
    write_json(meta, path)


def read_parquet(path: Path) -> pd.DataFrame:
    """Read a Parquet table, turning a missing or corrupt file into one clear ResultsError."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.exists():
        raise ResultsError(f"{path}: file not found")
    try:
        return pq.read_table(path).to_pandas()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ResultsError(f"{path}: not a readable Parquet file ({exc})") from None


def read_json(path: Path) -> dict:
    """Read a JSON mapping with one clear ResultsError if missing or malformed."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResultsError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path}: not readable JSON ({exc})") from None


def versions() -> dict[str, str]:
    """Installed versions of Python and the packages that shape the numbers."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


SIMD_FEATURES = ("AVX512_SKX", "AVX512F", "AVX2", "FMA3")  # they select numpy's float64 math


def cpu() -> dict:
    """What of the processor shapes the last bits: the machine and the SIMD features numpy
    dispatches its float64 transcendental functions on (AVX512_SKX brings SVML's sin, cos, tan,
    arctan2, exp, log and power, which differ from libm's by an ulp). The features of the
    dispatch this process uses: a portable one (smfbench/arithmetic.py) records an AVX-512
    processor as the AVX2 kind it computes as."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    def active(f: str) -> bool:
        # numpy >= 2.4 has no AVX512F-only target: AVX512F selects code only with AVX512_SKX
        if f == "AVX512F" and "AVX512F" not in __cpu_dispatch__:
            return bool(__cpu_features__.get("AVX512_SKX"))
        return bool(__cpu_features__.get(f))

    return {"machine": platform.machine(), "numpy_simd": [f for f in SIMD_FEATURES if active(f)]}


def other_arithmetic(stored_cpu: dict | None, start_over: str) -> str | None:
    """Why stored trials may not be resumed here: they were computed as another kind than this
    process computes as (their cpu(); None when the same or not recorded). start_over: how the
    caller's command starts over instead (its option), named at the message's end."""
    here = cpu()
    if not isinstance(stored_cpu, dict) or stored_cpu == here:
        return None
    return (
        f"computed as {stored_cpu.get('numpy_simd')} on {stored_cpu.get('machine')}, this "
        f"process computes as {here['numpy_simd']} on {here['machine']} (docs/usage.md: the "
        "portable arithmetic); refusing to mix them (resume with the arithmetic they were made "
        f"with, or start over: {start_over})"
    )


def machine_note(meta: dict) -> str | None:
    """Why a stored run may not re-run bit for bit here: its `cpu` differs from this one's (None
    when it is the same or the stored run did not record it)."""
    stored = meta.get("cpu")
    if not isinstance(stored, dict):
        return None
    here = cpu()
    if stored == here:
        return None
    return (
        f"stored on {stored.get('machine')} with numpy SIMD {stored.get('numpy_simd')}, re-run "
        f"on {here['machine']} with {here['numpy_simd']}: numpy's float64 sin, cos, tan, arctan2 "
        "and power differ by an ulp between them and a closed loop amplifies it; the stored "
        "results reproduce bit for bit only on the processor kind they were made on "
        "(regenerate with make results)"
    )


# how this machine dispatches float64 math as another processor kind did: the portable
# arithmetic (smfbench/arithmetic.py) is the AVX2 kind's; both of its variables are needed
# (numpy's alone leaves 130 of the check's values unequal on an AVX2 study re-run on AVX-512)
EMULATIONS = {("AVX2", "FMA3"): dict(arithmetic.PORTABLE_ENV)}


def emulation(meta: dict) -> dict[str, str | None] | None:
    """The environment changes (None: unset) under which a child process of this machine
    re-runs a study stored on another processor kind (machine_note) bit for bit, or None: the
    same machine type and either the processor's own dispatch (a study stored natively on this
    kind, re-run from a portable process) or a known emulation (EMULATIONS) this processor runs
    with numpy's dispatch targets named as it names them (numpy >= 2.4: X86_V3)."""
    from numpy._core._multiarray_umath import __cpu_features__

    stored = meta.get("cpu")
    if machine_note(meta) is None or not isinstance(stored, dict):
        return None
    if stored.get("machine") != platform.machine():
        return None
    if stored == native_cpu():
        return arithmetic.native_env()
    env = EMULATIONS.get(tuple(stored.get("numpy_simd") or ()))
    if env is None or "X86_V3" not in __cpu_features__ or not arithmetic.can_be_portable():
        return None
    return {**env, arithmetic.CHOICE_VAR: None}


@functools.lru_cache(maxsize=1)
def native_cpu() -> dict:
    """cpu() as this processor computes with its own dispatch: this process's, or (from a
    portable one) a child's started with the native environment."""
    from smfbench import ARITHMETIC

    if ARITHMETIC != "portable":
        return cpu()
    code = "import json, smfbench.store.results as r; print(json.dumps(r.cpu()))"
    env = {k: v for k, v in {**os.environ, **arithmetic.native_env()}.items() if v is not None}
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
        )
        return json.loads(out.stdout) if out.returncode == 0 else {}
    except (OSError, subprocess.SubprocessError, ValueError):
        return {}


def git_commit() -> str | None:
    """The commit of the source tree, if it is a git checkout."""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def check_writable(folder: Path) -> None:
    """Fail early, before any trial runs, if `folder` cannot be created or written."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".probe.", dir=folder)
        try:
            os.write(fd, b"x" * 4096)
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(tmp)
    except OSError as exc:
        raise ResultsError(
            f"{folder}: output folder is not writable ({exc.strerror or exc})"
        ) from None
