"""File helpers shared by the evaluation and the data tools: atomic writes, tolerant JSONL reading, fsynced JSONL appends.

Everything a run or a tool writes goes through here, so a kill (SIGKILL
included) never leaves a half-written file: whole files are written to a
temporary name and renamed, and JSONL logs are appended a fsynced line at a
time and read back skipping a torn last line.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from pathlib import Path


def _umask() -> int:
    """The process's umask: from /proc on Linux, else read by setting it back (under a lock)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


_UMASK_LOCK = threading.Lock()


def atomic_write(path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one, never a part.

    The bytes go to a temporary file in the same folder, are fsynced, and the
    file is renamed over ``path`` (``os.replace`` is atomic on POSIX and Windows).
    An existing file keeps its permission bits; a new one gets the usual
    ``0o666`` less the umask (``mkstemp``'s 0600 would hide a shared dataset's
    files from the rest of its group).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    try:
        mode = p.stat().st_mode & 0o7777
    except OSError:
        mode = 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def read_jsonl(path) -> list[dict]:
    """The JSON objects of a JSONL file, one per line; torn or garbled lines are skipped ([] when absent)."""
    p = Path(path)
    if not p.is_file():
        return []
    out = []
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def write_json(path, obj) -> Path:
    """``obj`` as indented JSON, atomically."""
    return atomic_write(path, json.dumps(obj, indent=2, ensure_ascii=False, sort_keys=True) + "\n")


class JsonlWriter:
    """Appends one JSON object per line, flushed and fsynced; safe to share between threads.

    A torn last line left by a kill would glue onto the next record, so an
    existing file that does not end in a newline gets one first.
    """

    def __init__(self, path):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            with open(path, "ab") as f:
                f.write(b"\n")
        self.f = open(path, "a", encoding="utf-8")
        self.lock = threading.Lock()

    def write(self, rec: dict) -> bool:
        """Append one line (False when the writer was closed: an interrupted run drops late records)."""
        line = json.dumps(rec, sort_keys=True) + "\n"
        with self.lock:
            if self.f.closed:
                return False
            self.f.write(line)
            self.f.flush()
            os.fsync(self.f.fileno())
        return True

    def close(self) -> None:
        """Close the file (later writes return False)."""
        with self.lock:
            self.f.close()
