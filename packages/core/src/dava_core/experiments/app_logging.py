"""One line per message in a ``dava-train`` / ``dava-tune`` log and on the terminal.

Under Hydra the root logger has handlers (the console, the run's log file), and Lightning's
top-level ``lightning`` logger (and, in a SLURM job, ``submitit``'s) keeps its own
console handler too, so every such record printed twice (once as ``INFO: ...``, once in
Hydra's format). Lightning also logs an advert for its cloud logger at every fit, and, with
torch >= 2.9, its pytree helper warns about a torch API it still uses. None of these is
about the run. :func:`tidy_library_logging` removes the second console handler, drops the
advert from the root's handlers and ignores that one deprecation warning (raised inside
Lightning, not by this project's code).
"""

from __future__ import annotations

import logging
import warnings

ADVERTS = ("litlogger",)  # substrings of third-party records that advertise, not inform
# loggers with a console handler of their own (submitit's: in a SLURM job's log)
LIBRARY_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric", "submitit")


class DropAdverts(logging.Filter):
    """Drops records whose message names one of :data:`ADVERTS`."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        return not any(a in msg for a in ADVERTS)


def tidy_library_logging() -> None:
    """Idempotent; call once the root logger has its handlers (after Hydra set it up and the
    run's file handler was added)."""
    root = logging.getLogger()
    if root.handlers:  # an app's handlers take every record: no library console of its own
        for name in LIBRARY_LOGGERS:
            lg = logging.getLogger(name)
            for h in list(lg.handlers):
                if type(h) is logging.StreamHandler:  # their console, not a file handler
                    lg.removeHandler(h)
            lg.propagate = True
    # without an app's handlers (a benchmark, a notebook) the libraries' own consoles print
    handlers = root.handlers or [h for name in LIBRARY_LOGGERS
                                 for h in logging.getLogger(name).handlers]
    for h in handlers:
        if not any(isinstance(f, DropAdverts) for f in h.filters):
            h.addFilter(DropAdverts())
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated")
