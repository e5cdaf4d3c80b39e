"""The episodes CSV: one row per episode, appended and flushed; damaged rows reported by line and
rerun; a lock against a second writer; files written atomically."""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from uav_marl.bench.harness import KEY_FIELDS, METRICS, ROW_FIELDS, EpisodeTask, HarnessError
from uav_marl.common.locks import FileLock


# ---------------------------------------------------------------------------------- CSV files
def _check_header(path: Path) -> None:
    """``HarnessError`` naming ``path`` unless its first line is the harness's header (read as
    bytes: nothing is changed in a file that is not an episodes file)."""
    with open(path, "rb") as f:
        first = f.readline(4096).rstrip(b"\r\n")
    if first != ",".join(ROW_FIELDS).encode():
        raise HarnessError(f"{path} is not an episodes file of this version (its first line is not the harness's "
                           "header); write to a new file")


def _repair_tail(path: Path) -> None:
    """Drop a partial last line left by an interrupted write (of a file whose header is checked;
    a first write cut inside the header leaves a prefix of it, which is emptied)."""
    with open(path, "rb") as f:
        start = f.read(4096)
    if b"\n" not in start and ",".join(ROW_FIELDS).encode().startswith(start):
        with open(path, "rb+") as f:
            f.truncate(0)
        return
    _check_header(path)
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


_INTEGER = ("width", "height", "n_uavs", "n_targets", "seed", "steps")  # parsed as int: seeds up to 2^63 - 1
_NUMERIC = {"sensing_radius", "comm_radius", "wall_seconds", *METRICS}
#: Episode seeds are integers in 0..MAX_SEED (the CSV's int64 column).
MAX_SEED = 2**63 - 1
#: Episodes per setting one command plans (larger studies: several --seed ranges).
MAX_EPISODES = 100_000


def read_rows(path: str | Path, warn: bool = True):
    """The valid episode rows of ``path`` as a DataFrame (empty with the right columns if absent).

    Keys stay as written (strings), numbers are parsed; a row that does not parse (cut short,
    merged with another, garbage) is left out and reported by its line number; a repeated key
    keeps its first row. A file whose header is not the harness's raises ``HarnessError``.
    """
    import pandas as pd

    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=list(ROW_FIELDS))
    if path.is_dir():
        raise HarnessError(f"{path} is a directory, not an episodes file")
    _check_header(path)
    # Bytes that are not UTF-8 stay as surrogates, so that such a row is reported like any damage.
    with open(path, newline="", errors="surrogateescape") as f:
        reader = csv.reader(f)
        next(reader, [])
        rows, bad, seen = [], [], set()
        while True:
            try:
                values = next(reader)
            except StopIteration:
                break
            except csv.Error:  # e.g. a field past csv's size limit: garbage
                bad.append(reader.line_num)
                continue
            line = reader.line_num
            if len(values) != len(ROW_FIELDS) or any(_undecodable(v) for v in values):
                if values:
                    bad.append(line)
                continue
            row = dict(zip(ROW_FIELDS, values))
            try:
                if not all(row[k] for k in KEY_FIELDS):  # the raw strings: no key may be empty
                    raise ValueError
                for name in _NUMERIC:
                    row[name] = float(row[name])
                for name in _INTEGER:
                    row[name] = int(row[name])
                    if not -MAX_SEED - 1 <= row[name] <= MAX_SEED:
                        raise ValueError
            except ValueError:
                bad.append(line)
                continue
            key = tuple(values[ROW_FIELDS.index(k)] for k in KEY_FIELDS)
            if key in seen:
                continue
            seen.add(key)
            rows.append(row)
    if bad and warn:
        shown = ", ".join(map(str, bad[:10])) + (" ..." if len(bad) > 10 else "")
        print(f"{path}: {len(bad)} damaged row(s) ignored (line {shown}); their episodes are run again",
              file=sys.stderr)
    df = pd.DataFrame(rows, columns=list(ROW_FIELDS))
    for name in ("width", "height", "n_uavs", "n_targets", "seed", "steps"):
        df[name] = df[name].astype("int64")
    return df


def _undecodable(text: str) -> bool:
    """A field holding bytes that were not UTF-8 (``surrogateescape``)."""
    return any("\udc80" <= c <= "\udcff" for c in text)


def row_key(row) -> tuple[str, ...]:
    values = []
    for k in KEY_FIELDS:
        v = row[k]
        if k in ("sensing_radius", "comm_radius"):
            v = float(v)
        elif k in ("n_uavs", "seed"):
            v = int(v)
        values.append(str(v))
    return tuple(values)


def rows_of(tasks: Sequence[EpisodeTask], df):
    """The rows of ``df`` that belong to ``tasks`` (a file may hold other runs' rows too)."""
    keys = {t.key for t in tasks}
    if df.empty:
        return df
    return df[[row_key(r) in keys for _, r in df.iterrows()]]


def existing_keys(path: str | Path) -> set[tuple[str, ...]]:
    df = read_rows(path)
    return {row_key(r) for _, r in df.iterrows()}


class RowWriter:
    """Appends rows to a CSV with a header, flushing each one; holds a lock file so that a second
    writer on the same CSV is refused instead of duplicating rows."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.is_dir():
            raise HarnessError(f"{self.path} is a directory; give a file name")
        if self.path.exists() and not self.path.is_file():  # /dev/null, a FIFO, a link to either
            raise HarnessError(f"{self.path} is not a regular file (rows are appended and synced to disk); "
                               "give a file name")
        self._lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._lock = self._take_lock()
        self.rows = 0
        self._file = None
        self._created = False
        try:  # whatever fails from here (an interrupt too) releases the lock and leaves nothing
            if self.path.exists() and self.path.stat().st_size:
                _repair_tail(self.path)
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._created = not self.path.exists()
            self._file = open(self.path, "a", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=ROW_FIELDS, lineterminator="\n")
            if new:
                self._writer.writeheader()
            self._file.flush()
            os.fsync(self._file.fileno())  # every row is synced: find out now, not after the episodes
        except BaseException as exc:
            if self._file is not None:
                self._file.close()
            if self._created:
                self.path.unlink(missing_ok=True)
            self._release_lock()
            if isinstance(exc, OSError):
                raise HarnessError(f"cannot write {self.path}: {exc.strerror or exc} (rows are appended and "
                                   "synced to disk as each episode ends)") from None
            raise

    def _take_lock(self) -> FileLock:
        return FileLock(self._lock_path, f"{self.path} is being written by another run; wait for it or use "
                        "another file", error=HarnessError).acquire()

    def _release_lock(self) -> None:
        self._lock.release()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows += 1

    def close(self) -> None:
        try:
            self._file.close()
            if self._created and not self.rows:  # a header-only file this writer made: not left behind
                self.path.unlink(missing_ok=True)
        finally:
            self._release_lock()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)
