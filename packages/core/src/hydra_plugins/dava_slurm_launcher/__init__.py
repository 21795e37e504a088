"""The SLURM launcher of ``sweeps/table1_slurm.yaml``: hydra-submitit-launcher's, with a job's
failure made SLURM's too. (Hydra takes launchers only from the ``hydra_plugins`` namespace.)

Hydra runs each job's task inside ``run_job``, which catches the task's exception and returns
it as a FAILED ``JobReturn``; submitit then sees a callable that returned, and SLURM records the
job COMPLETED though its cell failed. Here the job process fails with it: a dava error that has
already printed its one ``dava-train: error:`` line (an unreachable tracking server, a bad
config) exits with status 2 and nothing more; any other exception is raised again, so submitit
writes its traceback to the job's log. Either way SLURM's state (``sacct``, ``squeue``) says
FAILED and the launching ``dava-train`` reports the job.

Hydra imports every module of ``hydra_plugins`` when any Hydra app starts: this one imports
nothing of dava_core until a job runs, and defines nothing without the ``slurm`` extra.
"""

from __future__ import annotations

from typing import Any

try:
    from hydra_plugins.hydra_submitit_launcher.submitit_launcher import (
        SlurmLauncher as _SubmititSlurmLauncher,
    )
except ImportError:  # no `dava-core[slurm]`: sweeps/table1_slurm.yaml says how to install it
    _SubmititSlurmLauncher = None

if _SubmititSlurmLauncher is not None:
    from hydra.core.utils import JobReturn, JobStatus

    class SlurmLauncher(_SubmititSlurmLauncher):  # type: ignore[misc,valid-type]
        """``hydra/launcher: submitit_slurm`` whose jobs end FAILED in SLURM when their task
        fails."""

        def __call__(self, *args: Any, **kwargs: Any) -> JobReturn:
            ret: JobReturn = super().__call__(*args, **kwargs)
            if ret.status is JobStatus.FAILED:
                from dava_core.experiments.config import ConfigError
                from dava_core.experiments.tracking import TrackingError

                error = ret._return_value
                if isinstance(error, (TrackingError, ConfigError)):  # its line is printed
                    raise SystemExit(2)
                if isinstance(error, BaseException):
                    raise error
            return ret
