"""Where a result comes from: the source commit of the package and the machine it ran on.

The reproduction records both with every figure, and the report prints them, so that a committed
report names the code and the machine that made it.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path

__all__ = ["machine_description", "source_commit"]


@functools.cache
def source_commit() -> str:
    """The git commit of the checkout the package is imported from, with ``+dirty`` when its
    ``src/`` has uncommitted changes; ``"unknown (not a git checkout)"`` for an installed copy."""
    here = Path(__file__).resolve().parent
    try:
        run = functools.partial(subprocess.run, cwd=here, capture_output=True, text=True, timeout=10, check=True)
        sha = run(["git", "rev-parse", "HEAD"]).stdout.strip()
        dirty = run(["git", "status", "--porcelain", "--untracked-files=no", "--", str(here)]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return sha + ("+dirty" if dirty else "")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.cache
def machine_description() -> str:
    """CPU model, logical CPUs, OS and Python version, in one line."""
    return (f"{_cpu_model()}, {os.cpu_count()} CPUs, {platform.platform()}, "
            f"Python {platform.python_version()}")
