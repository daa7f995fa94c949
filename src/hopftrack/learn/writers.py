"""The training log's writer (``hopftrack train --logger``): TensorBoard, or Weights & Biases
through rsl_rl's own writer (:class:`rsl_rl.utils.WandbLogWriter`, which writes the TensorBoard
files too, in ``OUT/tb``, and sends each scalar to W&B).

W&B (the ``wandb`` extra) is used as wandb itself is configured: ``WANDB_MODE=offline`` keeps the
run on disk (``OUT/wandb/offline-run-*``; ``wandb sync`` uploads it later), ``WANDB_PROJECT``
names the project (default: hopftrack), ``WANDB_USERNAME`` the entity (rsl_rl's choice). The W&B
run is named after the run folder and its files live in the run folder (``OUT/wandb``, unless
``WANDB_DIR`` says otherwise); every start of ``train`` (``--resume`` too) is a W&B run of its own.
"""

from __future__ import annotations

import contextlib
import os

from hopftrack.errors import EnvironmentFailure, UsageError

#: the values of ``--logger``
LOGGERS = ("tensorboard", "wandb")
#: W&B's project when WANDB_PROJECT is not set
WANDB_PROJECT = "hopftrack"


def check_logger(name: str) -> str:
    """``name`` if it is one of :data:`LOGGERS` (and, for wandb, the extra is installed): a bad
    value is a UsageError, a missing wandb an EnvironmentFailure (each one line), before any work."""
    if name not in LOGGERS:
        raise UsageError(f"--logger {name[:60]!r}: must be one of {', '.join(LOGGERS)}")
    if name == "wandb":
        from hopftrack.extras import require

        require("wandb", "hopftrack train --logger wandb")
    return name


def make_writer(name: str, log_dir: str, purge_step: int | None = None, config=None):
    """A SummaryWriter-like writer for ``log_dir`` (TensorBoard's ``purge_step`` on a resume);
    ``close()`` ends the W&B run as well. ``config`` (a TrainConfig) goes to W&B's run config."""
    check_logger(name)
    if name == "tensorboard":
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(log_dir, purge_step=purge_step)
    return _wandb_writer(log_dir, purge_step, config)


@contextlib.contextmanager
def _environ(**values: str):
    """os.environ with ``values`` set where not set already, restored afterwards."""
    added = {k: v for k, v in values.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _wandb_writer(log_dir: str, purge_step: int | None, config):
    import wandb
    from rsl_rl.utils import WandbLogWriter
    from torch.utils.tensorboard import SummaryWriter

    class Writer(WandbLogWriter):
        """rsl_rl's W&B writer, plus what our loop needs of a SummaryWriter: ``purge_step`` (which
        rsl_rl's constructor does not pass on), ``close()`` ending the W&B run, and the wall-clock
        curves (tags ending in ``/time``, whose step is seconds) kept to TensorBoard: W&B's step
        must only grow, and it is the iteration here (W&B has its own time axis)."""

        def __init__(self, log_dir: str, project_name: str, purge_step: int | None):
            self._purge = purge_step
            super().__init__(log_dir, project_name)

        def _get_file_writer(self):
            if getattr(self, "_purge", None) is not None:
                self.purge_step, self._purge = self._purge, None
            return super()._get_file_writer()

        def add_scalar(self, tag, scalar_value, global_step=None, walltime=None, new_style=False):
            if tag.endswith("/time"):
                SummaryWriter.add_scalar(self, tag, scalar_value, global_step, walltime, new_style)
            else:
                super().add_scalar(tag, scalar_value, global_step, walltime, new_style)

        def close(self):
            super().close()
            self.stop()

    run_dir = os.path.dirname(os.path.abspath(log_dir))
    project = os.environ.get("WANDB_PROJECT", WANDB_PROJECT)
    try:
        with _environ(WANDB_DIR=run_dir):
            writer = Writer(log_dir, project, purge_step)
            if wandb.run is not None and wandb.run.name != os.path.basename(run_dir):
                wandb.run.name = os.path.basename(run_dir)  # rsl_rl names it after log_dir ("tb")
            if config is not None:
                writer.store_config(config.env, config.to_dict())
    except Exception as exc:  # no login, no network, a bad WANDB_* setting: wandb's own words, one line
        with contextlib.suppress(Exception):
            wandb.finish(exit_code=1)
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise EnvironmentFailure(f"--logger wandb: {type(exc).__name__}: {first} (log in with `wandb login`, "
                                 "or set WANDB_MODE=offline to keep the run on disk)") from None
    return writer
