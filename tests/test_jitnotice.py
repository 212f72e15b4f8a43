"""The compile notice (runtime/jitnotice.py): one line when Numba compiles the package's code, none
when it loads the same code from its disk cache or compiles someone else's."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

_PROBE = '''
import sys
from numba import njit
from myometrium.runtime.jitnotice import announce_compilation

said = []
announce_compilation(said.append, package="probe_pkg")
from probe_pkg.kern import double, triple

@njit
def other(x):  # not the package's: no notice
    return x - 1

other(1.0)
values = double(2.0), triple(2.0)
print(len(said), *values, flush=True)
'''

_KERN = '''
from numba import njit

@njit(cache=True)
def double(x):
    return 2.0 * x

@njit(cache=True)
def triple(x):
    return 3.0 * x
'''


def _run(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    return p.stdout.split()


def test_notice_once_on_compilation_and_never_on_a_cache_hit(tmp_path):
    pkg = tmp_path / "probe_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kern.py").write_text(textwrap.dedent(_KERN))
    # first process: two of the package's functions compiled, one notice; the other function none
    assert _run(tmp_path) == ["1", "4.0", "6.0"]
    # second process: both loaded from the disk cache, no compilation, no notice
    assert _run(tmp_path) == ["0", "4.0", "6.0"]
    # an edit recompiles that function: the notice again
    (pkg / "kern.py").write_text(textwrap.dedent(_KERN).replace("2.0 * x", "x + x"))
    assert _run(tmp_path) == ["1", "4.0", "6.0"]
