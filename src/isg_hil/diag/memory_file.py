"""The fault memory's non-volatile store: a JSON file replaced atomically, written off the control cycle.

`MemoryFile.save` hands a snapshot to a writer thread and returns at once (the HCU's 10 ms cycle
does not wait for the disk); the thread writes it to a temporary file in the same directory,
fsyncs it and renames it over the old one (POSIX rename is atomic), then fsyncs the directory. A
killed HCU therefore leaves either the previous or the new file, never a torn one, and loses at
most the changes of the last moments before the kill (a real ECU's NVM write has the same window).
`wait_written` lets a server delay its answer (0x78 responsePending) until a clear is on disk.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from pathlib import Path

FORMAT = "isg-hil fault memory 1"


class MemoryFileError(ValueError):
    """The fault memory file cannot be used (one-line message)."""


class MemoryFile:
    def __init__(self, path: Path | str):
        self.path = Path(path)
        self._pending: dict | None = None
        self._generation = 0                 # snapshots handed over
        self._written = 0                    # ... and on disk
        self._cond = threading.Condition()
        self._closed = False
        self.errors: list[str] = []
        self._thread = threading.Thread(target=self._run, name="fault-memory-writer", daemon=True)
        self._thread.start()

    def load(self) -> dict | None:
        """The stored snapshot, None without a file; a damaged file is kept aside and reported."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise MemoryFileError(f"{self.path}: cannot read the fault memory: {exc.strerror}") from None
        try:
            data = json.loads(text)
            if data.get("format") != FORMAT:
                raise ValueError(f"not a {FORMAT!r} file")
            return data
        except (ValueError, AttributeError) as exc:
            aside = self.path.with_name(self.path.name + ".damaged")
            os.replace(self.path, aside)
            self.errors.append(f"{self.path}: damaged fault memory ({exc}) moved to {aside}; starting empty")
            return None

    def save(self, snapshot: dict) -> int:
        """Queue `snapshot` for writing; returns its generation (for `wait_written`)."""
        with self._cond:
            self._pending = {"format": FORMAT, **snapshot}
            self._generation += 1
            self._cond.notify_all()
            return self._generation

    def written(self, generation: int) -> bool:
        with self._cond:
            return self._written >= generation

    def wait_written(self, generation: int, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self._written >= generation, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Write what is pending and stop the writer."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed)
                if self._pending is None and self._closed:
                    return
                snapshot, generation, self._pending = self._pending, self._generation, None
            try:
                self._write(snapshot)
            except OSError as exc:
                self.errors.append(f"{self.path}: cannot write the fault memory: {exc.strerror or exc}")
            with self._cond:
                self._written = generation
                self._cond.notify_all()

    def _write(self, snapshot: dict) -> None:
        directory = self.path.parent
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(snapshot, f, sort_keys=True)       # compact: json's C encoder, not its Python one
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def default_memory_path() -> Path:
    """`$ISG_HIL_HCU_MEMORY`, else `$XDG_STATE_HOME/isg-hil/hcu-fault-memory.json` (~/.local/state)."""
    env = os.environ.get("ISG_HIL_HCU_MEMORY")
    if env:
        return Path(env)
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "isg-hil" / "hcu-fault-memory.json"
