"""numba's on-disk cache of this package's kernels, kept valid across files.

numba checks a cached kernel against its own source file only. A kernel here calls kernels of
other files (the env's step calls the drive loop, the base controllers, the core's rotation
formula), and a cached caller keeps its compiled copy of those: after an edit of drive_loop.py
alone, or a `git pull` into an editable install that changes it, the env's step would run the
old drive loop. So every kernel of cspr_gym is checked against the digest of all the
package's Python files: any change of any of them recompiles them all (about 10 s, once).
Kernels of other packages are left as numba keeps them. Importing this module installs the
check; the modules that define cached kernels import it first.
"""

from __future__ import annotations

import functools
import hashlib
import os

from numba.core import caching

PACKAGE = os.path.dirname(os.path.abspath(__file__))


@functools.cache
def package_digest() -> bytes:
    """sha256 over the package's Python files (their paths inside it and their bytes), in order."""
    h = hashlib.sha256()
    for folder, dirs, files in os.walk(PACKAGE):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                h.update(os.path.relpath(path, PACKAGE).encode())
                with open(path, "rb") as f:
                    h.update(hashlib.sha256(f.read()).digest())
    return h.digest()


class PackageLocator:
    """numba's own choice of cache folder for a kernel of this package (the first of its
    locators that takes it), stamped with package_digest() in place of its file's hash."""

    @classmethod
    def from_function(cls, py_func, py_file):
        """numba's locator for a kernel of this package, stamped; None for any other file."""
        if not os.path.abspath(py_file).startswith(PACKAGE + os.sep):
            return None
        for other in caching.CacheImpl._locator_classes:
            if other is not cls:
                locator = other.from_function(py_func, py_file)
                if locator is not None:
                    locator.get_source_stamp = package_digest
                    return locator
        return None


def install() -> None:
    """Put PackageLocator first among numba's locators (once)."""
    classes = caching.CacheImpl._locator_classes
    if PackageLocator not in classes:
        classes.insert(0, PackageLocator)


install()
