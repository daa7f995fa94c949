"""Optional dependencies (pyproject's extras): checked before a command that needs one starts.

``demo``, ``eval``, ``train``, ``export`` and the rest need only the core dependencies; ``ablate``
(Ray) and ``sweep`` (Ray Tune + Optuna) need the ``sweep`` extra, imported only inside them;
``train --logger wandb`` needs the ``wandb`` extra.
"""

from __future__ import annotations

from importlib.util import find_spec

from hopftrack.errors import EnvironmentFailure

#: extra -> the modules it provides (pyproject.toml's [project.optional-dependencies])
EXTRAS = {"sweep": ("ray", "optuna"), "wandb": ("wandb",)}
#: the extras scripts/setup.sh installs (beside dev)
SETUP_INSTALLS = ("sweep",)


def require(extra: str, command: str, modules: tuple[str, ...] | None = None) -> None:
    """An EnvironmentFailure (one line, exit 1) naming the extra when one of its modules (or of
    ``modules``) is not installed."""
    missing = [m for m in (modules or EXTRAS[extra]) if find_spec(m) is None]
    if missing:
        setup = " (scripts/setup.sh installs it)" if extra in SETUP_INSTALLS else ""
        raise EnvironmentFailure(f"{command} needs {' and '.join(missing)}, which the '{extra}' extra installs: "
                                 f"pip install 'hopftrack[{extra}]'{setup}")
