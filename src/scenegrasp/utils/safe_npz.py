"""Reading ``.npz`` / ``.npy`` files from users without trusting them: no pickles, no zip bombs.

:func:`read_npz` and :func:`read_npy` replace ``np.load(path, allow_pickle=False)`` where the
file comes from outside (a prediction set to score, a depth map to predict on). They never
unpickle (an object array is refused unread), and they check sizes before reading anything
big:

* **Declared sizes, before decompressing.** The zip directory declares every member's
  uncompressed size. An archive whose members declare more than :data:`MAX_TOTAL_BYTES` in all
  (16 GiB), or, beyond :data:`RATIO_FREE_BYTES` (64 MiB), more than :data:`MAX_RATIO` (50)
  times the file's size on disk, is refused before a byte is inflated. Real arrays of floats
  compress by 1-3x (``np.savez`` stores them uncompressed, 1x); index arrays of repeated
  values compress far better, but always come with the float arrays they index, so a whole
  archive stays well under 50:1, while a zip bomb (e.g. 200 KB of zeros inflating to 200 MB,
  1000:1) is far above it. Files that expand to at most 64 MiB are accepted at any ratio (they
  cannot exhaust memory).
* **Declared sizes that lie.** Each member's ``.npy`` header (shape and dtype: a few hundred
  bytes) is read first, and ``header + prod(shape) * itemsize`` must equal the member's
  declared size, so the array allocated is never larger than the checked size; the data are
  then read into it with a bounded reader (:mod:`zipfile` stops at the declared size and checks
  the CRC, so a stream that inflates to more than it declares is an error, not a bigger
  array). For a ``.npy`` file the same header check is made against the file's size.

Errors are one line, ``<path>: <what is wrong>[; <what was expected>]``, of the class the
caller gives (default :class:`NpzError`, a :class:`~scenegrasp.config.ScenegraspError` and
``ValueError``).
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

from scenegrasp.config import ScenegraspError

__all__ = [
    "MAX_RATIO",
    "MAX_TOTAL_BYTES",
    "RATIO_FREE_BYTES",
    "NpzError",
    "npz_members",
    "read_npy",
    "read_npz",
]

#: The most an archive's members may declare uncompressed, in all (bytes).
MAX_TOTAL_BYTES = 16 << 30
#: Archives declaring at most this much uncompressed are accepted at any compression ratio.
RATIO_FREE_BYTES = 64 << 20
#: Beyond :data:`RATIO_FREE_BYTES`: the most the declared total may be, per byte on disk.
MAX_RATIO = 50
_MAX_HEADER = 10_000  # numpy's own limit on a .npy header
_READ_CHUNK = 16 << 20
_NPY_MAGIC = b"\x93NUMPY"

ErrorFactory = Callable[[str], Exception]


class NpzError(ScenegraspError, ValueError):
    """An ``.npz`` / ``.npy`` file that is unreadable, refused (pickles, zip bomb) or corrupt."""


class _Fail:
    def __init__(self, path: Path, expected: str, error: ErrorFactory) -> None:
        self.path, self.expected, self.error = path, expected, error

    def __call__(self, problem: str) -> Exception:
        tail = f"; {self.expected}" if self.expected else ""
        return self.error(f"{self.path}: {problem}{tail}")


def _mib(n: float) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}".replace(".0 ", " ")
    return f"{int(n)} bytes"


def _header(fh: IO[bytes], what: str, fail: _Fail) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of the ``.npy`` header at ``fh``'s position."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh, max_header_size=_MAX_HEADER)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh, max_header_size=_MAX_HEADER)
        else:
            raise fail(
                f"{what} is .npy format version {version[0]}.{version[1]}; expected 1.0 or 2.0"
            )
    except (ValueError, EOFError, OSError, zipfile.BadZipFile, zlib.error) as exc:
        if isinstance(exc, ScenegraspError):
            raise
        why = " ".join(str(exc).split())[:120]
        if isinstance(exc, (zipfile.BadZipFile, zlib.error, OSError)):
            raise fail(f"{what} is corrupt ({why})") from None
        raise fail(f"{what} has no valid .npy header ({why})") from None
    dtype = np.dtype(dtype)
    if dtype.hasobject:
        raise fail(
            f"{what} holds pickled Python objects (dtype {dtype}): refused unread, as "
            "unpickling could run code (only plain numeric and string arrays are read)"
        )
    if any(int(n) < 0 for n in shape):
        raise fail(f"{what} has a negative dimension in its shape {tuple(shape)}")
    return tuple(int(n) for n in shape), bool(fortran), dtype


def _shaped(flat: np.ndarray, shape: tuple[int, ...], fortran: bool) -> np.ndarray:
    if fortran:
        return flat.reshape(shape[::-1]).transpose()
    return flat.reshape(shape)


def _read_into(fh: IO[bytes], flat: np.ndarray) -> int:
    """Fill ``flat`` (contiguous) from ``fh``; returns the bytes read (short at end of file)."""
    buf = flat.view(np.uint8).data
    done = 0
    while done < len(buf):
        n = fh.readinto(buf[done : done + _READ_CHUNK])  # type: ignore[attr-defined]
        if not n:
            break
        done += n
    return done


def _member_array(zf: zipfile.ZipFile, info: zipfile.ZipInfo, fail: _Fail) -> np.ndarray:
    what = f"member {info.filename!r}"
    try:
        with zf.open(info) as fh:
            shape, fortran, dtype = _header(fh, what, fail)
            header_len = fh.tell()
            nbytes = math.prod(shape) * dtype.itemsize
            if header_len + nbytes != info.file_size:
                raise fail(
                    f"{what} declares shape {shape} of {dtype} ({header_len + nbytes} bytes with "
                    f"its header), but the archive says it holds {info.file_size} bytes: "
                    "truncated or forged"
                )
            flat = np.empty(math.prod(shape), dtype=dtype)
            if nbytes and _read_into(fh, flat) != nbytes:
                raise fail(f"{what} is truncated (fewer bytes than its shape {shape} needs)")
            if fh.read(1):  # cannot happen (zipfile stops at the declared size); the CRC check
                raise fail(f"{what} holds more data than it declares: corrupt or forged")
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        if isinstance(exc, ScenegraspError):
            raise
        raise fail(f"{what} is corrupt ({' '.join(str(exc).split())[:120]})") from None
    return _shaped(flat, shape, fortran)


def read_npz(
    path: str | os.PathLike[str],
    keys: Iterable[str] | None = None,
    *,
    expected: str = "",
    error: ErrorFactory = NpzError,
    max_total_bytes: int = MAX_TOTAL_BYTES,
    max_ratio: float = MAX_RATIO,
) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` (module docstring: no pickles, sizes checked first).

    Args:
        path: the file.
        keys: the arrays to read (others are size-checked but not read); ``None``: all.
        expected: appended to every message (what the file should be, how to get one).
        error: the exception class (or factory) raised with the one-line message.
        max_total_bytes, max_ratio: the limits of :data:`MAX_TOTAL_BYTES`, :data:`MAX_RATIO`.

    Returns:
        ``{name: array}`` for the ``<name>.npy`` members (among ``keys``).
    """
    path = Path(path)
    fail = _Fail(path, expected, error)
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise fail(f"not a readable .npz file ({exc.strerror or exc})") from None
    if size == 0:
        raise fail("not a readable .npz file (it is empty, 0 bytes)")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        if head.startswith(b"PK"):
            why = "truncated or corrupt: its zip directory cannot be read"
        elif head.startswith(_NPY_MAGIC):
            why = "a single .npy array, not an .npz archive"
        else:
            why = f"not a zip archive; first bytes {head.hex(' ')}"
        raise fail(f"not a readable .npz file ({why})") from None
    with zf:
        infos = [i for i in zf.infolist() if not i.is_dir()]
        for info in infos:
            if info.flag_bits & 0x1:
                raise fail(f"member {info.filename!r} is encrypted; .npz members never are")
            if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise fail(
                    f"member {info.filename!r} uses zip compression method "
                    f"{info.compress_type}; .npz files are stored or deflated"
                )
        total = sum(i.file_size for i in infos)
        if total > max_total_bytes or (total > RATIO_FREE_BYTES and total > max_ratio * size):
            big = max(infos, key=lambda i: i.file_size)
            raise fail(
                f"refused before decompressing, a likely zip bomb: its members declare "
                f"{_mib(total)} uncompressed in a {_mib(size)} file ({total / size:.0f}:1; "
                f"the largest, {big.filename!r}, {_mib(big.file_size)}); the limits are "
                f"{max_ratio:g}:1 above {_mib(RATIO_FREE_BYTES)} and {_mib(max_total_bytes)} "
                "in all (scenegrasp.utils.safe_npz)"
            )
        wanted = None if keys is None else set(keys)
        out: dict[str, Any] = {}
        for info in infos:
            name = info.filename
            if not name.endswith(".npy"):
                continue
            key = name[: -len(".npy")]
            if wanted is None or key in wanted:
                out[key] = _member_array(zf, info, fail)
    return out


def npz_members(path: str | os.PathLike[str]) -> list[str]:
    """The array names of an ``.npz`` (its ``.npy`` members), without reading them; ``[]`` for a
    file that is not a readable zip archive."""
    try:
        with zipfile.ZipFile(path) as zf:
            return [n[: -len(".npy")] for n in zf.namelist() if n.endswith(".npy")]
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return []


def read_npy(
    path: str | os.PathLike[str], *, expected: str = "", error: ErrorFactory = NpzError
) -> np.ndarray:
    """The array of a ``.npy`` file: no pickles (an object array is refused unread), and the
    header's shape must match the file's size (a truncated file is said to be one)."""
    path = Path(path)
    fail = _Fail(path, expected, error)
    try:
        size = path.stat().st_size
        fh = open(path, "rb")
    except OSError as exc:
        raise fail(f"not a readable .npy file ({exc.strerror or exc})") from None
    with fh:
        head = fh.read(8)
        if size == 0:
            raise fail("not a readable .npy file (it is empty, 0 bytes)")
        if not head.startswith(_NPY_MAGIC):
            if head.startswith(b"PK"):
                why = "an .npz archive (np.savez), not a single .npy array"
            else:
                why = f"no .npy header; first bytes {head.hex(' ')}"
            raise fail(f"not a readable .npy file ({why})")
        fh.seek(0)
        shape, fortran, dtype = _header(fh, "the array", fail)
        header_len = fh.tell()
        nbytes = math.prod(shape) * dtype.itemsize
        if header_len + nbytes > size:
            raise fail(
                f"truncated: its header says shape {shape} of {dtype} ({nbytes} bytes), but "
                f"the file holds {size - header_len} bytes after the header"
            )
        if header_len + nbytes < size:
            raise fail(
                f"corrupt: {size - header_len - nbytes} bytes after the {shape} {dtype} array "
                "its header describes"
            )
        flat = np.empty(math.prod(shape), dtype=dtype)
        if nbytes and _read_into(fh, flat) != nbytes:
            raise fail(f"truncated: fewer bytes than its shape {shape} needs")
    return _shaped(flat, shape, fortran)
