"""The run log: ``DIR/myometrium.log``."""

from __future__ import annotations

import logging
from pathlib import Path

__all__ = ["LOG_NAME", "get_logger"]

#: file name of the log inside a run's output directory
LOG_NAME = "myometrium.log"

_LOGGER = "myometrium.runtime"


def get_logger(out_dir: str | Path | None = None) -> logging.Logger:
    """The package's run logger, writing to ``out_dir/myometrium.log`` (appending).

    One log file is active at a time: calling with another directory moves the file handler
    there (a process runs one reproduction at a time). With ``out_dir=None`` the logger is
    returned as it is. Messages do not propagate to the root logger, so nothing is printed.
    """
    log = logging.getLogger(_LOGGER)
    log.setLevel(logging.INFO)
    log.propagate = False
    if out_dir is None:
        return log
    path = (Path(out_dir) / LOG_NAME).resolve()
    for h in list(log.handlers):
        if isinstance(h, logging.FileHandler):
            if Path(h.baseFilename) == path:
                return log
            log.removeHandler(h)
            h.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    fh = logging.FileHandler(path, encoding="utf-8")
    fh.setFormatter(
        logging.Formatter("%(asctime)s %(levelname)s [pid %(process)d] %(message)s", "%Y-%m-%dT%H:%M:%S")
    )
    log.addHandler(fh)
    return log
