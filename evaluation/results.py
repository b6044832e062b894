"""The files a benchmark writes its episodes to: an append-only log ``results.jsonl`` and a ``results.json`` snapshot.

``results.jsonl`` (JSON lines) is the record a run appends to: a header line ``{"format": "minik-results",
"suite": NAME, "schema_version": 1}``, then one episode dict per line, each written with a single ``write`` and
fsync'd, so a finished episode survives a crash or a kill, and a 100,000-episode sweep appends a line per episode
instead of rewriting the whole file. Only newline-terminated lines count: a torn last line (the process was killed
mid-write) is ignored when the log is read and cut off before the next append. A malformed line anywhere else is an
error naming the file and the line. A key that occurs twice (an episode rerun to keep its trajectory) counts once,
its last line winning.

``results.json`` is the whole set of episodes as one JSON object ``{"suite", "schema_version", "episodes"}``, the
format earlier versions wrote after every episode, for the tools that read it: :func:`write_snapshot` writes it
atomically (temp file, fsync, ``os.replace``, fsync of the folder). A run reads both files (a ``results.json``
without a log, from an earlier version, is resumed) and first copies into the log the episodes only the snapshot
has, so that from then on the log alone holds every episode.

:func:`load_results` reads either format into the same dict shape.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

SCHEMA_VERSION = 1
LOG_FORMAT = "minik-results"


def result_paths(path: str | Path) -> tuple[Path, Path]:
    """``(log, snapshot)``: ``X.jsonl`` and ``X.json`` for a results path ``X.json``, ``X.jsonl`` or ``X``."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".json", ".jsonl") else path
    return stem.with_name(f"{stem.name}.jsonl"), stem.with_name(f"{stem.name}.json")


def load_results(path: str | Path) -> dict:
    """A ``results.json`` snapshot or a ``results.jsonl`` log as ``{"suite", "schema_version", "episodes"}``."""
    path = Path(path)
    if path.suffix != ".jsonl":
        text = path.read_text()
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            data = None  # not one JSON document: perhaps a log under another name
        if isinstance(data, dict) and "episodes" in data:
            _check_version(path, data.get("schema_version", 0))
            return data
    header, episodes, _ = read_log(path)
    if header is None:
        raise ValueError(f"{path}: empty log (no complete header line); not a results file yet")
    return {"suite": header["suite"], "schema_version": header["schema_version"], "episodes": episodes}


def read_log(path: str | Path) -> tuple[dict | None, list[dict], int]:
    """``(header, episodes, end)`` of a log: the header (None when the file is empty or its header line torn), the
    episodes (one per key, the last line winning, in first-seen order) and the byte offset after the last complete
    line (where the next line goes)."""
    path = Path(path)
    header: dict | None = None
    episodes: dict[str, dict] = {}
    end = 0
    with path.open("rb") as f:
        for number, line in enumerate(f, start=1):
            if not line.endswith(b"\n"):
                break  # a torn last line: the writer was killed mid-line
            try:
                entry = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise ValueError(f"{path}: line {number} is not valid JSON ({exc}); only a torn last line is "
                                 f"skipped") from None
            if header is None:
                if not (isinstance(entry, dict) and entry.get("format") == LOG_FORMAT and "suite" in entry):
                    raise ValueError(f"{path}: line 1 is not a minik results header "
                                     f"({{\"format\": \"{LOG_FORMAT}\", \"suite\": ...}})")
                _check_version(path, entry.get("schema_version", 0))
                header = entry
            elif isinstance(entry, dict) and "key" in entry:
                episodes[entry["key"]] = entry
            else:
                raise ValueError(f"{path}: line {number} is not an episode record (no 'key')")
            end += len(line)
    return header, list(episodes.values()), end


def _check_version(path: Path, version: Any) -> None:
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise ValueError(f"{path}: schema_version {version!r} is newer than this code ({SCHEMA_VERSION})")


def load_stored(path: str | Path, suite_name: str) -> tuple[dict[str, dict], set[str]]:
    """``(stored, logged)``: every stored episode of a results path by key (log and snapshot, the log winning; {}
    when neither exists) and the keys the log has. Results of another suite are an error: they would be mixed into
    this one's summary."""
    log, snapshot = result_paths(path)
    stored: dict[str, dict] = {}
    logged: set[str] = set()
    for source in (snapshot, log):
        if not source.exists():
            continue
        if source == log:
            header, episodes, _ = read_log(log)
            suite = header["suite"] if header is not None else suite_name  # empty: nothing stored yet
            logged = {e["key"] for e in episodes}
        else:
            data = load_results(snapshot)
            suite, episodes = data["suite"], data["episodes"]
        if suite != suite_name:
            raise ValueError(f"{source} holds results of suite {suite!r}, not {suite_name!r}; write to another "
                             f"folder")
        stored.update((e["key"], e) for e in episodes)
    return stored, logged


class ResultsLog:
    """The append side of a ``results.jsonl``: :meth:`open` it, :meth:`append` every finished episode, :meth:`close`.

    ``open`` creates the file with its header (or rewrites a header-less, torn one), cuts off a torn last line, and
    appends the ``missing`` episodes (those only a ``results.json`` snapshot has).
    """

    def __init__(self, path: str | Path, suite_name: str) -> None:
        self.path = result_paths(path)[0]
        self.suite_name = suite_name
        self._file: IO[bytes] | None = None

    def open(self, missing: Iterable[dict] = ()) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        header, _, end = read_log(self.path) if self.path.exists() else (None, [], 0)
        created = header is None
        self._file = self.path.open("r+b" if not created else "wb")
        if created:
            self._write_line({"format": LOG_FORMAT, "suite": self.suite_name, "schema_version": SCHEMA_VERSION})
        else:
            self._file.truncate(end)  # a torn last line would glue itself to the next one
            self._file.seek(end)
        for episode in missing:
            self._write_line(episode, sync=False)
        self._sync()
        if created:
            sync_folder(self.path.parent)  # the new file's name is durable too

    def append(self, episode: dict) -> None:
        """Write one finished episode and fsync it: once this returns, a kill loses nothing of it."""
        self._write_line(episode)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def _write_line(self, entry: dict, sync: bool = True) -> None:
        if self._file is None:
            raise RuntimeError(f"{self.path} is not open; call open() first")
        self._file.write(json.dumps(entry).encode() + b"\n")  # json.dumps escapes newlines: one record, one line
        if sync:
            self._sync()

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())


def write_snapshot(path: str | Path, suite_name: str, episodes: Iterable[dict]) -> Path:
    """``results.json`` of ``episodes``, atomically: a reader sees the old file or the new one, never half of one,
    and after a crash the new one is either complete on disk or absent (fsync of the file and the folder)."""
    snapshot = result_paths(path)[1]
    snapshot.parent.mkdir(parents=True, exist_ok=True)
    tmp = snapshot.with_name(f".{snapshot.name}.{os.getpid()}.tmp")
    with tmp.open("w") as f:
        json.dump({"suite": suite_name, "schema_version": SCHEMA_VERSION, "episodes": list(episodes)}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, snapshot)
    sync_folder(snapshot.parent)
    return snapshot


def sync_folder(folder: Path) -> None:
    """fsync a folder, so that a file created or renamed in it survives a crash (POSIX; a no-op elsewhere)."""
    if os.name != "posix":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
