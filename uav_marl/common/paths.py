"""Where the shipped models and the committed results are, whatever the current folder.

``UAV_MARL_RESULTS`` (an environment variable) or the ``results/`` folder beside the installed
package (a source checkout or an editable install) holds the committed results; shipped models are
in its ``models/`` folder, or in ``UAV_MARL_MODELS`` when set. Commands that write take their output
folder from the command line; nothing here depends on the current folder.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[2]


def results_dir() -> Path:
    """The committed results: ``$UAV_MARL_RESULTS`` or ``<checkout>/results``."""
    env = os.environ.get("UAV_MARL_RESULTS")
    return Path(env).expanduser() if env else PACKAGE_ROOT / "results"


def models_dir() -> Path:
    """The shipped models: ``$UAV_MARL_MODELS`` or ``results_dir() / "models"``."""
    env = os.environ.get("UAV_MARL_MODELS")
    return Path(env).expanduser() if env else results_dir() / "models"


def shipped_models(method: str, root: Path | None = None) -> list[Path]:
    """The shipped policies of ``method`` (``models/<method>/seed_<k>.json``), by seed."""
    folder = (root or models_dir()) / method
    found = [p for p in folder.glob("seed_*.json") if p.stem[5:].isdigit()]
    return sorted(found, key=lambda p: int(p.stem[5:]))
