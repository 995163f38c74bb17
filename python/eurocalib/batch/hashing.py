"""Content hashes of a step's inputs and outputs, and of the eurocalib install, with the
(path, size, mtime_ns) cache of OUT/hashes.json."""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

# ---------------------------------------------------------------------------------------------
# Content hashes

def _sha256_file(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


class _Hasher:
    """SHA-256 of files and folders with a cache keyed on (path, size, mtime_ns).

    A folder's hash is the SHA-256 of its sorted `relative-path NUL file-hash LF` lines (every
    file below it, symbolic links followed), so renaming a file inside it changes the hash."""

    def __init__(self, cache: dict):
        self.cache = cache        # abs path -> [size, mtime_ns, sha256]
        self.used = {}            # entries read or made here (returned to the coordinator)

    def file(self, path: str, st=None) -> str:
        st = st or os.stat(path)
        for known in (self.used, self.cache):
            hit = known.get(path)
            if hit is not None and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
                digest = hit[2]
                break
        else:
            digest = _sha256_file(path)
        self.used[path] = [st.st_size, st.st_mtime_ns, digest]
        return digest

    def files_below(self, root: str) -> dict:
        """{relative path: [size, mtime_ns, sha256]} of every file below the folder root."""
        out, seen = {}, set()
        for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
            real = os.path.realpath(dirpath)
            if real in seen:  # a link back up the tree
                dirnames[:] = []
                continue
            seen.add(real)
            dirnames.sort()
            for name in filenames:
                p = os.path.join(dirpath, name)
                try:
                    st = os.stat(p)
                except FileNotFoundError:  # a dangling link
                    continue
                digest = self.file(p, st)
                out[os.path.relpath(p, root)] = [st.st_size, st.st_mtime_ns, digest]
        return out

    def path(self, path: str) -> str:
        if os.path.isdir(path):
            h = hashlib.sha256()
            for rel, entry in sorted(self.files_below(path).items()):
                h.update(f"{rel}\0{entry[2]}\n".encode())
            return "dir:" + h.hexdigest()
        return self.file(path)


def _package_files() -> list:
    """The files whose content defines what a step computes: the eurocalib package (Python and
    the compiled core) and data_specs (the schemas `validate` applies)."""
    from eurocalib.util import SPECS_DIR

    pkg = Path(__file__).resolve().parent
    files = {p for p in pkg.rglob("*") if p.suffix in (".py", ".so") and "__pycache__" not in p.parts and p.is_file()}
    files |= {p for p in SPECS_DIR.rglob("*") if p.is_file()}
    return [(p, Path(os.path.relpath(p, pkg.parent))) for p in sorted(files)]


def _tool_fingerprint(hasher: _Hasher) -> str:
    import platform

    h = hashlib.sha256(f"python {platform.python_version()}\n".encode())
    for p, rel in _package_files():
        h.update(f"{rel.as_posix()}\0{hasher.file(str(p))}\n".encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _worker_fingerprint() -> str:
    return _tool_fingerprint(_Hasher({}))
