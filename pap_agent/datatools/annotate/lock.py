"""One ``pap annotate`` server per dataset: a lock file in ``<dataset>/.pap_annotate`` held while serving.

Two servers on one dataset would each keep their own drafts and item lists;
the lock (an advisory ``flock``, released by the kernel when the process
ends, so a killed server leaves no stale lock) makes the second one stop at
start and say which process holds the dataset.
"""

from __future__ import annotations

import datetime
import getpass
import json
import os
import socket
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

LOCK_NAME = "server.lock"


class DatasetBusy(RuntimeError):
    """Another server holds the dataset (the message says which)."""


class DatasetLock:
    """The lock on ``state_dir/server.lock``: `acquire` or `DatasetBusy`; `release` (or the process's end) frees it.

    Args:
      state_dir: the dataset's ``.pap_annotate`` folder (created), already checked to lie inside the dataset.
      url: the address this server answers (recorded for the next one's message; without the token).
    """

    def __init__(self, state_dir: Path, url: str = ""):
        self.path = Path(state_dir) / LOCK_NAME
        self.url = url
        self._file = None

    def acquire(self) -> "DatasetLock":
        """Take the lock, recording who holds it; `DatasetBusy` when another process does."""
        if fcntl is None:  # pragma: no cover
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            try:
                who = json.loads(f.read() or "{}")
            except json.JSONDecodeError:
                who = {}
            f.close()
            raise DatasetBusy(
                f"{self.path.parent.parent} is already being served by pid {who.get('pid', '?')} "
                f"({who.get('user', '?')}@{who.get('host', '?')}, {who.get('url') or 'address unknown'}, since {who.get('since', '?')}): "
                "use that server, or stop it first"
            ) from None
        f.seek(0)
        f.truncate()
        now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        f.write(json.dumps(dict(pid=os.getpid(), user=getpass.getuser(), host=socket.gethostname(), url=self.url, since=now)))
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        """Free the lock (the file stays; its content names the last holder)."""
        if self._file is not None:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    def __enter__(self) -> "DatasetLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
