"""Where the studies live: the storage URL (``--storage``, ``$UAV_MARL_STORAGE``, the default SQLite
file), its password from ``$UAV_MARL_DB_PASSWORD``, URLs printed only with the password hidden, and
Optuna's RDB storage opened with heartbeats and retry of stale trials."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import optuna

from uav_marl.common.errors import UsageError

DEFAULT_DIR = Path("runs/tuning")
DEFAULT_STORAGE = f"sqlite:///{DEFAULT_DIR / 'studies.db'}"


def looks_like_url(url: str) -> bool:
    """Whether ``url`` is a storage URL (``scheme://rest``; ``sqlite:///`` alone names no file)."""
    scheme, sep, rest = url.partition("://")
    if not sep or not scheme or not rest:
        return False
    return not (scheme.startswith("sqlite") and rest in ("/", ""))  # sqlite:/// names no file


def resolve_storage_url(url: str | None) -> str:
    """The storage URL to open: ``url``, ``$UAV_MARL_STORAGE`` or the default SQLite file.

    SQLite: a relative path's folder is created (like every output under ``runs/``); an absolute
    path's folder must exist (``UsageError`` otherwise: nothing is created at the file-system root).
    A plain ``postgresql://`` URL uses SQLAlchemy's default driver (psycopg 3 since SQLAlchemy 2.1;
    the ``[postgres]`` extra installs it and psycopg2); ``postgresql+psycopg2://`` picks psycopg2.
    """
    url = url or os.environ.get("UAV_MARL_STORAGE") or DEFAULT_STORAGE
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///"):])
        if path.is_absolute():
            if not path.parent.is_dir():
                raise UsageError(f"--storage {url}: folder {path.parent} does not exist; create it or name "
                                 "another file (a relative path's folder is created)")
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
        return url
    password = os.environ.get("UAV_MARL_DB_PASSWORD")
    if password:
        from sqlalchemy.engine import make_url

        parsed = make_url(url)
        if parsed.username and parsed.password is None:
            url = parsed.set(password=password).render_as_string(hide_password=False)
    return url


def redact(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # not a URL SQLAlchemy can parse: print only its scheme
        return url.split("://", 1)[0] + "://..."


def open_storage(url: str, heartbeat: int = 30) -> optuna.storages.RDBStorage:
    """An RDB storage with heartbeats and retry of stale trials; a clear error if it cannot open."""
    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        engine_kwargs["connect_args"] = {"timeout": 60}
    else:
        engine_kwargs["pool_pre_ping"] = True
    try:
        return optuna.storages.RDBStorage(
            url,
            engine_kwargs=engine_kwargs,
            heartbeat_interval=heartbeat,
            grace_period=2 * heartbeat,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=3),
        )
    except Exception as exc:  # SQLAlchemy / driver errors: name the (redacted) URL, not the secret
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(f"cannot open storage {redact(url)}: {type(exc).__name__}: "
                         f"{redact_text(detail, url)}") from None


def redact_text(text: str, url: str) -> str:
    """``text`` with the URL and its ``:password@`` part masked (only there: a short password is
    not masked wherever its letters occur)."""
    try:
        from sqlalchemy.engine import make_url

        password = make_url(url).password
    except Exception:
        password = None
    text = text.replace(url, redact(url))
    return text.replace(f":{password}@", ":***@") if password else text
