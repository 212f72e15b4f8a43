"""The hash of the code a task runs: what makes a stored result belong to the code now installed.

A stored result may be reused only if the code that made it is the code that would make it now.
:func:`code_hash` is the SHA-256 of the source files a task function can execute:

* the module that defines the function (all of it: module-level constants and helpers are part
  of the computation);
* every module of the package that the function can reach through imports, transitively: the
  imports at the top of its module, those inside the function itself and inside the module-level
  functions and classes it names (recursively, read with :mod:`ast`), and from there every import
  of every module reached (read by :func:`myometrium._jitcache._imports`, the import scanner that
  keeps Numba's cache consistent; a statement-like line in a docstring only makes the set larger),
  with the ``__init__.py`` of every package above each of them (importing a module runs them).

Why this set. A task's result depends on the code it executes, and in this package a task reaches
other modules only through import statements (the one module loaded by name, the figure
registry :mod:`myometrium.experiments.registry`, lists figures and is never called by a task: its
module list, which grows with every figure, is outside every task's hash), so the static import
graph holds all code the task can run. The
restriction at the first level -- the task's own module -- to the imports the task can reach keeps
a figure's results when only its drawing changes: ``experiments/noise.py`` imports
``plotting/noise.py`` inside the function that draws, not inside its tasks, so an edit of the
figure's plot or claims does not invalidate hours of simulation, while an edit of the engine, a
kernel, the physics, an analysis or the task's module does. Third-party libraries are represented
by the package version in the task key (:func:`myometrium.runtime.store.task_key`), not hashed.

The hash covers file contents and paths relative to the package (``myometrium/engine.py``), never
absolute paths or modification times, so it is the same in pool and Dask worker processes and on
other machines running the same code. It is computed once per module and process.

References
----------
Ferro, Somazzi & Sornette (the paper's figures are what the stored results reproduce).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import marshal
import sys
from collections.abc import Callable
from pathlib import Path

from .._jitcache import _imports

__all__ = ["code_files", "code_hash"]

#: The package's source folder (``.../myometrium``).
PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def _reachable_import_text(tree: ast.Module, qualname: str) -> str:
    """The import statements of a module that the function ``qualname`` can execute, as source
    text: module-level imports, and imports inside the function and inside every module-level
    function or class it names, transitively."""
    top = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
    stmts = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    # statements at module level that are not definitions may import too (try/except ImportError,
    # if TYPE_CHECKING): take every import nested in them
    for n in tree.body:
        if not isinstance(n, (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            stmts += [m for m in ast.walk(n) if isinstance(m, (ast.Import, ast.ImportFrom))]
    todo, seen = [qualname.split(".")[0]], set()
    while todo:
        name = todo.pop()
        if name in seen or name not in top:
            continue
        seen.add(name)
        for m in ast.walk(top[name]):
            if isinstance(m, (ast.Import, ast.ImportFrom)):
                stmts.append(m)
            elif isinstance(m, ast.Name) and m.id in top:
                todo.append(m.id)
    return "\n".join(ast.unparse(s) for s in stmts)


def _closure(start: set[Path], root: Path) -> set[Path]:
    files, todo = set(start), list(start)
    while todo:
        p = todo.pop()
        for q in _imports(p, p.read_bytes(), root):
            if q not in files:
                files.add(q)
                todo.append(q)
    return files


@functools.lru_cache(maxsize=None)
def _files_of(module: str, qualname: str) -> tuple[tuple[str, bytes], ...]:
    mod = sys.modules.get(module)
    src = getattr(mod, "__file__", None)
    if not src or not str(src).endswith(".py") or not Path(src).is_file():
        return ()
    path = Path(src).resolve()
    root = PACKAGE_ROOT
    text = path.read_bytes()
    first = _imports(path, _reachable_import_text(ast.parse(text), qualname).encode(), root)
    files = _closure(first, root)
    # importing a module runs the __init__.py of every package above it
    for f in list(files) + ([path] if root in path.parents else []):
        for d in f.parents:
            if d == root.parent or root not in d.parents and d != root:
                break
            if (d / "__init__.py").is_file():
                files.add(d / "__init__.py")
    files.discard(path)
    # name files by their path inside the package; a task module outside it by its module name
    own = str(path.relative_to(root.parent)) if root in path.parents else f"<module {module}>"
    out = [(own, text)] + [(str(p.relative_to(root.parent)), p.read_bytes()) for p in files]
    return tuple(sorted(out))


def code_files(fn: Callable) -> list[str]:
    """The source files :func:`code_hash` covers for ``fn`` (paths relative to the package's
    parent folder; the function's own module first-sorted among them)."""
    return [name for name, _ in _files_of(fn.__module__, fn.__qualname__)]


def code_hash(fn: Callable) -> str:
    """SHA-256 (hex) of the source of ``fn``'s module and of the package modules it can reach
    (module docstring). A function without a source file (defined interactively) is hashed by
    its compiled code object instead."""
    files = _files_of(fn.__module__, fn.__qualname__)
    h = hashlib.sha256()
    if not files:
        h.update(b"<code object>")
        h.update(marshal.dumps(fn.__code__))
    for name, data in files:
        h.update(name.replace("\\", "/").encode())
        h.update(b"\0")
        h.update(hashlib.sha256(data).digest())
    return h.hexdigest()
