"""The reading rules, in one place (docs/safety.md).

- A file that a run, a checkpoint or an agent names is a bare name inside that folder: no
  folder part, no '..', not absolute, not a link, and a regular file (a FIFO or a device would
  block or stream forever): `check_named_file`.
- Every file is read within a size bound checked from the file system before it is read, and
  JSON within a nesting depth, so no input exhausts memory, the stack or the clock:
  `read_bounded`, `read_json` (YAML configs: `cspr_gym.values.read_yaml`).
- An npz's arrays are checked from their headers (names, shapes, dtypes, bytes) against what
  the reader expects before any array is read: `load_npz`. A 2 kB file whose header declares a
  terabyte is refused by name, never allocated.

numpy only; every refusal is a ValueError (FileNotFoundError for a missing file) naming the file.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import stat
import zipfile

import numpy as np

MAX_JSON_BYTES = 16 << 20  # a state.json, agent.json, ILC table or report
MAX_CONFIG_BYTES = 1 << 20  # a training config (the committed ones are about 1 kB)
MAX_DEPTH = 32  # nesting of a JSON or YAML document (the project's own go 5 deep)
MAX_NPZ_BYTES = 8 << 30  # the arrays of one npz, as its headers declare them


def physical_memory() -> int | None:
    """The machine's memory in bytes (None where the system does not say): what a size that
    depends on the machine (a batch of copies, a replay buffer) is checked against."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def check_regular_file(path: str | os.PathLike, what: str, allow_link: bool = False) -> os.stat_result:
    """path is a regular file itself (not a link, a FIFO, a device or a folder); its lstat.
    allow_link: a path the user typed may be a link to a regular file (its stat)."""
    path = pathlib.Path(path)
    try:
        st = os.stat(path) if allow_link else os.lstat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist") from None
    except OSError as e:
        raise ValueError(f"{what} {str(path)!r} cannot be read: {e.strerror or e}") from None
    if stat.S_ISLNK(st.st_mode):
        raise ValueError(f"{what} {str(path)!r} is a symbolic link; it must be a file of its own (a link may point "
                         "anywhere, another run's files included)")
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "not a file"
        raise ValueError(f"{what} {str(path)!r} is {kind}; a regular file is required")
    return st


def check_bare_name(name, what: str, example: str) -> str:
    """name is a plain file name (a str with no folder part, no '..', no NUL)."""
    from cspr_gym.core.errors import short_repr

    if (not isinstance(name, str) or name in ("", ".", "..") or pathlib.PurePosixPath(name).name != name
            or "\\" in name or "\0" in name or "/" in name):
        raise ValueError(f"{what} is {short_repr(name)}; it must name a file of its own folder (a plain file name "
                         f"such as {example!r}), never a path")
    return name


def check_named_file(folder: str | os.PathLike, name, what: str, example: str) -> pathlib.Path:
    """folder / name, where name is a bare name and the file a regular one of folder's own."""
    check_bare_name(name, what, example)
    path = pathlib.Path(folder) / name
    check_regular_file(path, what)
    return path


def read_bounded(path: str | os.PathLike, what: str, max_bytes: int, allow_link: bool = False) -> bytes:
    """The bytes of a regular file of at most max_bytes (the size checked before reading)."""
    st = check_regular_file(path, what, allow_link)
    if st.st_size > max_bytes:
        raise ValueError(f"{what} {str(path)!r} is {st.st_size:,} bytes; at most {max_bytes:,} are read")
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:  # grew while read
        raise ValueError(f"{what} {str(path)!r} is over {max_bytes:,} bytes")
    return data


def check_depth(obj, what: str, max_depth: int = MAX_DEPTH) -> None:
    """Refuse lists and dicts nested deeper than max_depth (walked without recursion)."""
    stack = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list, tuple)):
            if depth > max_depth:
                raise ValueError(f"{what} is nested more than {max_depth} levels deep")
            stack.extend((v, depth + 1) for v in (node.values() if isinstance(node, dict) else node))


def read_json(path: str | os.PathLike, what: str, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_DEPTH,
              allow_link: bool = False):
    """A JSON document from a regular file, bounded in size and depth; refusals name the file."""
    data = read_bounded(path, what, max_bytes, allow_link)
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{what} {str(path)!r} is not valid JSON: {e}") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} is nested too deeply to read (at most {max_depth} levels)") from None
    check_depth(obj, f"{what} {str(path)!r}", max_depth)
    return obj


def _shape_text(shape) -> str:
    return "(" + ", ".join("N" if d is None else str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


def npz_headers(path: str | os.PathLike, what: str, max_bytes: int = MAX_NPZ_BYTES) -> dict:
    """{name: (shape, dtype)} of every array of an npz, read from the headers only; refused are a
    member that is no .npy, an object dtype (which would need a pickle) and arrays that declare
    more than max_bytes together."""
    check_regular_file(path, what)
    out, total = {}, 0
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                if not info.filename.endswith(".npy"):
                    raise ValueError(f"member {info.filename!r} is not a .npy array")
                with z.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                    elif version == (2, 0):
                        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                    else:
                        raise ValueError(f"member {info.filename!r} has .npy format {version}; 1.0 or 2.0 is read")
                if dtype.hasobject:
                    raise ValueError(f"array {info.filename[:-4]!r} holds Python objects (dtype {dtype}), which "
                                     "only a pickle can hold")
                total += math.prod(shape) * dtype.itemsize
                if total > max_bytes:
                    raise ValueError(f"its arrays declare more than {max_bytes:,} bytes (array "
                                     f"{info.filename[:-4]!r} of shape {shape}, dtype {dtype})")
                out[info.filename[:-4]] = (tuple(shape), dtype)
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"{what} {str(path)!r} is damaged or not an npz: {e}") from None
    except ValueError as e:
        raise ValueError(f"{what} {str(path)!r}: {e}") from None
    return out


def load_npz(path: str | os.PathLike, what: str, spec: dict, optional: tuple = (), max_dim: int = 10**7) -> dict:
    """The arrays of an npz, each checked from its header before any is read.

    spec: {name: (shape, kinds)}: shape a tuple of ints, None (any length up to max_dim) or
    a letter (any length up to max_dim, the same wherever the letter recurs); kinds the dtype
    kinds allowed ("b" bool, "i"/"u" integers, "f" floats). Names not in spec are refused, names
    in `optional` may be missing."""
    headers = npz_headers(path, what)
    missing = [n for n in spec if n not in headers and n not in optional]
    if missing:
        raise ValueError(f"{what} {str(path)!r} lacks the array(s) {missing}")
    extra = sorted(set(headers) - set(spec))
    if extra:
        raise ValueError(f"{what} {str(path)!r} holds array(s) {extra} that it should not; expected {sorted(spec)}")
    dims: dict = {}
    for name, (shape, dtype) in headers.items():
        want, kinds = spec[name]
        ok = len(shape) == len(want) and dtype.kind in kinds
        for got, w in zip(shape, want) if ok else ():
            if isinstance(w, int):
                ok = ok and got == w
            else:
                ok = ok and got <= max_dim
                if isinstance(w, str):
                    ok = ok and dims.setdefault(w, got) == got
        if not ok:
            raise ValueError(f"{what} {str(path)!r}: array {name!r} has shape {shape} and dtype {dtype}; expected "
                             f"shape {_shape_text(want)} of dtype kind {' or '.join(kinds)}")
    try:
        with np.load(path, allow_pickle=False) as d:
            return {name: d[name] for name in headers}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{what} {str(path)!r} is damaged: {e}") from None


def zip_declared_bytes(path: str | os.PathLike, what: str, max_bytes: int) -> None:
    """Refuse a zip archive whose members declare more than max_bytes uncompressed (a zip bomb)."""
    check_regular_file(path, what)
    try:
        with zipfile.ZipFile(path) as z:
            total = sum(i.file_size for i in z.infolist())
    except (OSError, zipfile.BadZipFile) as e:
        raise ValueError(f"{what} {str(path)!r} is damaged or not a zip archive: {e}") from None
    if total > max_bytes:
        raise ValueError(f"{what} {str(path)!r} declares {total:,} bytes uncompressed; at most {max_bytes:,}")
