"""Atomic file writes: a reader or a crash never sees a half-written file."""

from __future__ import annotations

import json
import os
import tempfile

# every temporary file or folder cspr_gym makes starts with TEMP_PREFIX (a folder being replaced
# is set aside under OLD_PREFIX): a name the project owns, so a resumed run or the next ship
# removes what a kill left behind and never a file of the user's (docs/safety.md)
TEMP_PREFIX = ".cspr-tmp-"
OLD_PREFIX = ".cspr-old-"


def atomic_write(path: str, write, binary: bool = False) -> None:
    """Call write(f) on a temporary file in path's folder, fsync, then rename it onto path."""
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path!r} is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=TEMP_PREFIX, suffix="-" + os.path.basename(path))
    except OSError as e:
        raise PermissionError(f"cannot write {path!r}: {e.strerror or e}") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # as an ordinary open() would create it, not mkstemp's 0600
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_json(obj, path) -> None:
    """Write obj as JSON (indented) atomically."""
    atomic_write(str(path), lambda f: json.dump(obj, f, indent=2))
