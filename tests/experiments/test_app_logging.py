"""Clean logs: Lightning's advert line is dropped, every other record kept, with or without an
app's handlers on the root logger (dava-train, or a benchmark script)."""

from __future__ import annotations

import io
import logging

import pytest
from dava_core.experiments.app_logging import tidy_library_logging


@pytest.mark.parametrize("app_handler", [False, True], ids=["library-console", "app-root"])
def test_the_advert_is_dropped_and_the_rest_kept(app_handler: bool, monkeypatch) -> None:
    root, lib = logging.getLogger(), logging.getLogger("lightning.pytorch")
    out = io.StringIO()
    handler = logging.StreamHandler(out)
    monkeypatch.setattr(root, "handlers", [handler] if app_handler else [])
    monkeypatch.setattr(lib, "handlers", [] if app_handler else [handler])
    monkeypatch.setattr(lib, "propagate", app_handler)
    monkeypatch.setattr(lib, "level", logging.INFO)
    tidy_library_logging()
    lib.info("Tip: for seamless cloud logging, try installing litlogger")
    lib.info("`Trainer.fit` stopped: `max_epochs=1` reached.")
    lines = out.getvalue().splitlines()
    assert lines == ["`Trainer.fit` stopped: `max_epochs=1` reached."]


def test_a_library_console_is_removed_under_an_app_so_each_record_prints_once(
        monkeypatch) -> None:
    """submitit (in a SLURM job) logs through a console handler of its own and to the root:
    under dava-train's handlers each of its records is one line."""
    root, lib = logging.getLogger(), logging.getLogger("submitit")
    out = io.StringIO()
    monkeypatch.setattr(root, "handlers", [logging.StreamHandler(out)])
    monkeypatch.setattr(lib, "handlers", [logging.StreamHandler(out)])
    monkeypatch.setattr(lib, "propagate", True)
    monkeypatch.setattr(lib, "level", logging.INFO)
    lib.info("Requeued job 11")
    assert out.getvalue().splitlines() == ["Requeued job 11"] * 2  # as it was
    out.truncate(0), out.seek(0)
    tidy_library_logging()
    lib.info("Requeued job 11")
    assert out.getvalue().splitlines() == ["Requeued job 11"]
