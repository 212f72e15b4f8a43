"""Keep Numba's on-disk cache consistent with the package's sources.

Numba invalidates a cached function only when *its own* source file changes. A kernel in
``kernels/sweep.py`` inlines ``model/equations.drift``; after an edit of ``equations.py`` (a new
control law, say) Numba would silently reload the old compiled kernel. So at import the package
hashes the sources that compiled code can depend on and, when the hash differs from the one recorded
beside the cache, deletes the cached machine code (``*.nbi``/``*.nbc`` in the package's
``__pycache__`` folders): the next call recompiles. Nothing is done when ``NUMBA_CACHE_DIR`` points
elsewhere or the package folder is read-only (Numba then caches in its own per-user folder, keyed by
the source path).

The sources hashed (:func:`compiled_sources`): every module that defines compiled code (its text
has ``@njit``, ``njit(``, ``@jit``, ``@intrinsic``, ``@overload``, ``@vectorize``,
``@guvectorize`` or ``@stencil``), and every module of the package that those import, transitively
(compiled code reads the globals of the modules it imports from, and calls only compiled functions,
which are defined in such modules). An edit elsewhere (plotting, the CLI, the analyses, the
benchmark driver) keeps the compiled kernels (a recompilation costs ~2-3 min). If a source cannot
be read, every ``.py`` file is hashed.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-sources.sha1"


#: Text that marks a module defining compiled code (a plain substring test: a regular expression
#: over the ~95 sources cost ~40 ms at every import)
_COMPILED = (b"@njit", b"njit(", b"@jit", b"@intrinsic", b"@overload", b"@vectorize", b"@guvectorize",
             b"@stencil")


_FROM = re.compile(rb"^[ \t]*from[ \t]+(\.+[\w.]*|\w[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(rb"^[ \t]*import[ \t]+([^\n]*)", re.M)


def _imports(path: Path, text: bytes, root: Path) -> set[Path]:
    """The package's own modules that ``path`` imports (relative imports, and absolute ones of the
    package), as files under ``root``. Read from the text by regular expressions (an AST walk cost
    ~0.3 s at every import of the package): a statement-like line in a docstring may add a file,
    which only makes the hash more conservative."""
    package = root.name.encode()
    targets = []
    for m in _FROM.finditer(text):
        spec, names = m.group(1), m.group(2)
        if spec.startswith(b"."):
            dots = len(spec) - len(spec.lstrip(b"."))
            base = path.parent
            for _ in range(dots - 1):
                base = base.parent
            rest = spec[dots:]
        elif spec.split(b".")[0] == package:
            base, rest = root.parent, spec
        else:
            continue
        mod = base.joinpath(*rest.decode().split(".")) if rest else base
        targets += [mod.with_suffix(".py"), mod / "__init__.py"]
        for name in re.sub(rb"#.*", b"", names).strip(b"()").split(b","):  # submodules
            name = name.split()[0] if name.split() else b""
            if name and name != b"*":
                targets.append(mod / f"{name.decode()}.py")
    for m in _IMPORT.finditer(text):
        for name in re.sub(rb"#.*", b"", m.group(1)).split(b","):
            parts = name.split()
            if parts and parts[0].split(b".")[0] == package:
                mod = root.parent.joinpath(*parts[0].decode().split("."))
                targets += [mod.with_suffix(".py"), mod / "__init__.py"]
    # paths joined from resolved ones (parents and names only), so comparable without resolve()
    return {t for t in targets if root in t.parents and os.path.isfile(t)}


def compiled_sources(root: Path = _ROOT) -> list[Path]:
    """The sources compiled code can depend on (module docstring); every ``.py`` file if one of
    them cannot be read."""
    root = root.resolve()
    every = sorted(root.rglob("*.py"))
    try:
        texts = {p: p.read_bytes() for p in every}
        files = {p for p, t in texts.items() if any(m in t for m in _COMPILED)}
        todo = list(files)
        while todo:
            p = todo.pop()
            for q in _imports(p, texts.get(p) or p.read_bytes(), root):
                if q not in files:
                    files.add(q)
                    todo.append(q)
    except (OSError, UnicodeDecodeError, ValueError):
        return every
    return sorted(files)


def sources_hash(root: Path = _ROOT) -> str:
    root = root.resolve()
    h = hashlib.sha1()
    for p in compiled_sources(root):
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
