"""Keep Numba's on-disk cache consistent with the package's sources.

Numba invalidates a cached function only when *its own* source file changes. A kernel in
``kernels/sweep.py`` inlines ``model/equations.drift``; after an edit of ``equations.py`` (a new
control law, say) Numba would silently reload the old compiled kernel. So at import the package
hashes all of its ``.py`` sources and, when the hash differs from the one recorded beside the cache,
deletes the cached machine code (``*.nbi``/``*.nbc`` in the package's ``__pycache__`` folders): the
next call recompiles. Nothing is done when ``NUMBA_CACHE_DIR`` points elsewhere or the package
folder is read-only (Numba then caches in its own per-user folder, keyed by the source path).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-sources.sha1"


def sources_hash(root: Path = _ROOT) -> str:
    h = hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def ensure_fresh(root: Path = _ROOT, stamp: Path = _STAMP) -> bool:
    """Delete stale Numba cache files under ``root``; returns True when it deleted (or found) a
    mismatch. Safe against concurrent imports: a missing cache file only means a recompilation."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    try:
        digest = sources_hash(root)
        if stamp.exists() and stamp.read_text().strip() == digest:
            return False
        for pattern in ("*.nbi", "*.nbc"):
            for f in root.rglob(f"__pycache__/{pattern}"):
                try:
                    f.unlink()
                except FileNotFoundError:
                    pass
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
        return True
    except OSError:  # read-only installation: nothing to keep consistent here
        return False
