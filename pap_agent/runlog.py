"""The write side of a resumable run: one fsynced log line per task, its mask written before it.

``pap eval`` (`pap_agent.eval.runner.run_eval`) and ``pap dataset
pseudo`` (`pap_agent.datatools.pseudo.run_pseudo`) both compute a
``(record, mask PNG bytes or None)`` per task, on any executor
(`pap_agent.executors`), and write it here, in the calling process:

1. the mask, atomically, at ``run_dir / record["mask_file"]``;
2. then the record, as one flushed and fsynced line of ``run_dir/results.jsonl``.

So after any kill, SIGKILL included, a line means its mask is on disk, and a
rerun skips exactly the tasks whose latest line is not errored
(`todo_of`). A record is *errored* (``"errored": true``, with a
``"failure"`` dict) when an infrastructure or input error kept it from being
a result.
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import Callable, Sequence, TypeVar

from .executors import ExecutorSpec, run_tasks
from .failures import FailureKind
from .files import JsonlWriter, atomic_write, read_jsonl

T = TypeVar("T")
LOG_NAME = "results.jsonl"


def latest_records(run_dir, key: str = "sample_id") -> dict[str, dict]:
    """``{key: last record}`` of a run's log (a torn or garbled line is skipped)."""
    return {r[key]: r for r in read_jsonl(Path(run_dir) / LOG_NAME) if key in r}


def todo_of(tasks: Sequence[T], key_of: Callable[[T], str], latest: dict[str, dict]) -> list[T]:
    """The tasks without a record, or whose latest record is errored (what a rerun redoes)."""
    return [t for t in tasks if key_of(t) not in latest or latest[key_of(t)].get("errored")]


def _is_backend_error(rec: dict) -> bool:
    return bool(rec.get("errored")) and (rec.get("failure") or {}).get("kind") == FailureKind.BACKEND_ERROR.value


@dataclasses.dataclass
class LoggedRun:
    """What `run_logged` did."""

    written: int  # records written by this call
    stopped: str | None  # why it stopped early (too many backend errors in a row), else None


def run_logged(
    todo: Sequence[T],
    run_dir,
    setup: Callable[[], Callable[[T], tuple[dict, bytes | None]]],
    spec: ExecutorSpec,
    *,
    max_errors: int = 0,
    on_record: Callable[[dict], None] | None = None,
    describe_failure: Callable[[dict], str] = lambda f: str(f),
) -> LoggedRun:
    """Compute ``todo`` on the executor and log each result (mask first, then the fsynced line).

    Args:
      todo: the tasks to (re)do.
      run_dir: the run folder; the log is ``run_dir/results.jsonl``.
      setup: ``() -> compute``, ``compute(task) -> (record, mask PNG bytes or
        None)``, where the record names its mask in ``mask_file`` (relative to
        ``run_dir``); see `run_tasks`.
      spec: the executor.
      max_errors: stop after this many backend errors in a row (0: never).
      on_record: called with every written record, one at a time (progress, counts).
      describe_failure: the text of a record's failure for the stop message.

    Raises:
      KeyboardInterrupt: after the log is closed; every written record is on disk.
    """
    run_dir = Path(run_dir)
    writer = JsonlWriter(run_dir / LOG_NAME)
    lock = threading.Lock()
    stop = threading.Event()
    stopped: list[str] = []
    streak = [0]
    written = [0]

    def sink(task: T, result: tuple[dict, bytes | None]) -> None:
        rec, png = result
        if png is not None:
            atomic_write(run_dir / rec["mask_file"], png)
        if not writer.write(rec):
            return  # the run was interrupted: a late record is dropped (its task is redone)
        with lock:
            written[0] += 1
            streak[0] = streak[0] + 1 if _is_backend_error(rec) else 0
            if max_errors and streak[0] >= max_errors and not stop.is_set():
                stopped.append(f"{streak[0]} samples in a row hit a backend error (last: {describe_failure(rec.get('failure'))[:200]})")
                stop.set()
            if on_record is not None:
                on_record(rec)

    try:
        run_tasks(todo, setup, sink, spec, stop)
    except KeyboardInterrupt:
        stop.set()
        raise
    finally:
        writer.close()
    return LoggedRun(written[0], stopped[0] if stopped else None)
