"""Throughput of `pap dataset pseudo`, `pap eval` and `pap dataset qa` against a loopback VLM server with a fixed latency per request.

Both commands run in this process through the CLI (`pap ... --vlm-base-url URL`), with the colour detector and
box segmenter stand-ins, on small generated panoramas (256x128, a red box in each, two questions per panorama;
the routing image 512 px wide, `--route-width 512`, not the default 2000 px that would upscale them). Every
question costs one routing request, answered `--delay` seconds after it arrives (the server answers requests
concurrently), so with W workers the ideal is W / delay questions per second until something else saturates.
For `pap dataset qa` a task is one panorama: one request with its seven images (the 256x128 panorama and six
32 px faces), answered with two questions.

For each command, executor (local threads, Ray actors) and worker count, it reports the wall time of the
command, the questions per second over the whole command, and the steady rate between the first and the last
result written (which leaves out the Ray actors' start: each actor imports the pipeline before its first
question). Every command uses one persistent JAX compilation cache folder, filled first by an untimed run on
one panorama, so neither executor compiles during the timed runs (each Ray actor reads the cache the command
names). For Ray it also records, per actor, the seconds from the actor's process start to its first task
(executors' "ray actors" log line). Ray runs on a local instance started here with 8 logical CPUs on 127.0.0.1
(the actors mostly wait on the server). Each run writes into a fresh folder, so nothing is resumed.

    python benchmarks/engine_throughput.py --command pseudo --executor local
    python benchmarks/engine_throughput.py --command pseudo --executor ray
    python benchmarks/engine_throughput.py --command pseudo --executor ray --workers 8 --tasks-per-actor 4   # 2 actors
    python benchmarks/engine_throughput.py --command eval --executor local
    python benchmarks/engine_throughput.py --command eval --executor ray
    python benchmarks/engine_throughput.py --command qa --executor local
    python benchmarks/engine_throughput.py --command qa --executor ray
    python benchmarks/engine_throughput.py --table     # writes the section of benchmarks/RESULTS.md

Each invocation adds its rows to benchmarks/engine_throughput.json (the table reads them all).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.latency_server import LatencyServer  # noqa: E402

ROUTE = '{"grid_boxes": [5, 6, 7, 8], "object_name": "red box", "object_part": "red box", "small": false}'
QA = "\n".join(json.dumps(dict(object="red box", affordance_question=q)) for q in ("Where can I put my cup?", "Which object holds my keys?"))
ROWS = Path(__file__).with_name("engine_throughput.json")
STANDINS = ["--detector", "color:220,40,40", "--segmenter", "box", "--view-size", "96", "--route-width", "512", "--no-progress", "--vlm-retries", "0"]


def make_inputs(root: Path, n: int) -> None:
    """``n`` 256x128 panoramas with a red box each, and their QA queue (scripted)."""
    from panogeo.io import write_image

    from pap_agent.cli import main as cli_main

    rng = np.random.default_rng(0)
    for i in range(n):
        img = (np.full((128, 256, 3), 120) + rng.integers(0, 20, (128, 256, 3))).astype(np.uint8)
        x0 = int(rng.integers(10, 200))
        img[55:75, x0 : x0 + int(rng.integers(20, 45))] = (220, 40, 40)
        write_image(root / "panos" / "room" / f"pano{i:03d}.png", img)
    (root / "qa.json").write_text(json.dumps([QA]))
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli_main(["dataset", "qa", str(root / "panos"), "--out", str(root / "qa"), "--scripted-vlm", str(root / "qa.json"), "--no-progress", "--erp-width", "256", "--face-size", "32"]) == 0


def watch(log: Path, stop: threading.Event, times: list[float]) -> None:
    """Record when each new line of ``log`` appears (polling)."""
    seen = 0
    while not stop.is_set():
        if log.is_file():
            n = log.read_bytes().count(b"\n")
            times.extend([time.perf_counter()] * (n - seen))
            seen = max(seen, n)
        time.sleep(0.02)


class ActorLines(logging.Handler):
    """Collects the executors' "ray actors: {...}" lines (seconds from each actor's process start to its first task)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.summaries: list[dict] = []

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if msg.startswith("ray actors: "):
            self.summaries.append(json.loads(msg[len("ray actors: "):]))


def run_one(command: str, executor: str, workers: int, root: Path, url: str, dataset: Path | None, cache: Path, limit: int | None = None, tasks_per_actor: int = 1) -> dict:
    from pap_agent.cli import main as cli_main

    out = Path(tempfile.mkdtemp(dir=root, prefix=f"{command}-{executor}-{workers}-"))
    http = ["--vlm-base-url", url, "--vlm-model", "m"]
    if command == "pseudo":
        argv = ["dataset", "pseudo", str(root / "panos"), "--out", str(out / "ds"), "--queue", str(root / "qa"), *http, *STANDINS]
        log = out / "ds" / ".pap_pseudo" / "results.jsonl"
    elif command == "qa":
        argv = ["dataset", "qa", str(root / "panos"), "--out", str(out / "qa"), *http, "--erp-width", "256", "--face-size", "32", "--no-progress", "--vlm-retries", "0"]
        log = out / "qa" / "answers.jsonl"
    else:
        argv = ["eval", str(dataset), "--out", str(out / "run"), *http, *STANDINS]
        log = out / "run" / "results.jsonl"
    argv += ["--workers", str(workers), "--executor", executor, "--compilation-cache", str(cache)]
    argv += ["--limit", str(limit)] if limit else []
    argv += ["--ray-tasks-per-actor", str(tasks_per_actor)] if tasks_per_actor > 1 else []
    actors = ActorLines()
    log_of = logging.getLogger("pap_agent.executors")
    log_of.addHandler(actors)
    log_of.setLevel(logging.INFO)
    times: list[float] = []
    stop = threading.Event()
    t = threading.Thread(target=watch, args=(log, stop, times), daemon=True)
    t.start()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = cli_main(argv)
    wall = time.perf_counter() - t0
    log_of.removeHandler(actors)
    time.sleep(0.1)
    stop.set()
    t.join()
    n = log.read_bytes().count(b"\n")
    steady = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else float("nan")
    row = dict(command=command, executor=executor, workers=workers, tasks_per_actor=tasks_per_actor, questions=n, rc=rc, wall_s=round(wall, 2), per_s=round(n / wall, 3), steady_per_s=round(steady, 3), first_result_s=round(times[0] - t0, 2) if times else None)
    if actors.summaries:
        row["actor_first_task_s"] = actors.summaries[-1]  # the pipeline's pool (pseudo with --queue runs no QA step)
    return row


def measure(args) -> None:
    root = Path(tempfile.mkdtemp(prefix="pap-engine-bench-"))
    make_inputs(root, args.panoramas)
    server = LatencyServer(QA if args.command == "qa" else ROUTE, delay=args.delay)
    dataset = None
    if args.command == "eval":  # the labels of a local pseudo run are the dataset
        from pap_agent.cli import main as cli_main

        with contextlib.redirect_stdout(io.StringIO()):
            server.delay = 0.0
            assert cli_main(["dataset", "pseudo", str(root / "panos"), "--out", str(root / "labels"), "--queue", str(root / "qa"), "--vlm-base-url", server.url, "--vlm-model", "m", *STANDINS, "--workers", "4"]) == 0
            server.delay = args.delay
        dataset = root / "labels"
    cache = Path(tempfile.gettempdir()) / "pap-engine-bench-jax"  # shared by every invocation: kernels compile once
    with contextlib.redirect_stdout(io.StringIO()):
        run_one(args.command, "local", 1, root, server.url, dataset, cache, limit=1)  # untimed: fills the compilation cache
    if args.executor == "ray":
        from pap_agent.executors import init_ray

        init_ray(num_cpus=8, log_to_driver=False)  # on 127.0.0.1
    rows = []
    for w in args.workers:
        row = dict(run_one(args.command, args.executor, w, root, server.url, dataset, cache, tasks_per_actor=args.tasks_per_actor), delay_s=args.delay, cores=os.cpu_count(), load=round(os.getloadavg()[0], 1), when=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        print(json.dumps(row), flush=True)
        rows.append(row)
    server.close()
    old = json.loads(ROWS.read_text()) if ROWS.is_file() else []
    keep = [r for r in old if _key(r) not in {_key(x) for x in rows}]
    ROWS.write_text(json.dumps(keep + rows, indent=1) + "\n")


def _key(r: dict) -> tuple:
    """A row's configuration: command, executor, workers and tasks per Ray actor (1 in rows from before the option)."""
    return r["command"], r["executor"], r["workers"], r.get("tasks_per_actor", 1)


def _workers(r: dict) -> str:
    """The workers cell: ``8``, or ``8 (2 actors x 4)`` with several tasks per Ray actor."""
    from pap_agent.executors import ExecutorSpec

    k = r.get("tasks_per_actor", 1)
    return str(r["workers"]) if k == 1 else f"{r['workers']} ({ExecutorSpec('ray', r['workers'], tasks_per_actor=k).actors} actors x {k})"


def table() -> None:
    from _results import replace_section

    rows = json.loads(ROWS.read_text())
    base = {r["command"]: r for r in rows if r["executor"] == "local" and r["workers"] == 1}
    lines = [
        "<!-- engine -->",
        "## Data engine and evaluation throughput (`benchmarks/engine_throughput.py`)",
        "",
        f"Loopback VLM server answering each request {rows[0]['delay_s']:g} s after it arrives (concurrently), colour detector and box segmenter",
        f"stand-ins, {next(r['questions'] for r in rows if r['command'] != 'qa')} questions (256x128 panoramas, `--route-width 512`, one routing request each); {rows[0]['cores']} cores, shared with other jobs (load average in",
        "the table). `pap dataset qa`: one task per panorama (one request with its seven images). Ray: a local instance with 8 logical",
        "CPUs on 127.0.0.1, one actor per worker, or `(A actors x K)` with `--ray-tasks-per-actor K` (K tasks at once on an actor's threads). *q/s* (tasks per second) is over the whole command; *steady q/s*",
        "between the first and the last result (without the actors' start); *speedup* is q/s over local with 1 worker of the same command;",
        "*actor start s*: the slowest actor's seconds from its process start to its first task (rows measured since the runs share one",
        "warm compilation cache; '-' before). Rows carry their own load average: compare rows of one `when` session only.",
        "",
        "| command | executor | workers | wall s | q/s | steady q/s | first result s | actor start s | speedup | load | when |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    names = {"pseudo": "dataset pseudo", "eval": "eval", "qa": "dataset qa"}
    for r in sorted(rows, key=lambda r: (list(names).index(r["command"]),) + _key(r)[1:]):
        speed = r["per_s"] / base[r["command"]]["per_s"] if r["command"] in base else float("nan")
        actor = r.get("actor_first_task_s", {}).get("first_task_s_max")
        lines.append(f"| `pap {names[r['command']]}` | {r['executor']} | {_workers(r)} | {r['wall_s']:.1f} | {r['per_s']:.2f} | {r['steady_per_s']:.2f} | {r['first_result_s']:.1f} | {'-' if actor is None else f'{actor:.1f}'} | {speed:.2f}x | {r['load']} | {r['when'][:16]} |")
    lines += [
        "",
        "The server never saturates here (it answers every request concurrently after 1 s); the two shared cores do. Local threads",
        "grow less than the worker count (`pap dataset pseudo` 1.9x at 2 workers, 2.8x at 4, 3.5x at 8 in the 2026-12-25 rows, against the 2026-12-17 single worker), as each question also",
        "costs the pipeline's own CPU work (routing image, gaze views, back-projection, PNG encoding). `pap dataset qa` does little",
        "besides waiting (seven small images per panorama), so its threads follow the worker count to 8; before the commands' HTTP",
        "clients let `--workers` requests be in flight (a client allowed 4), 8 QA workers ran 3.84 tasks/s against 3.80 for 4 (16",
        "panoramas, the same session).",
        "",
        "**Ray against threads (2026-12-25 11:29-11:33 rows, 32 questions, a warm compilation cache, load 1.6-5.2).** With 8",
        "workers as 2 actors of 4 tasks (`--ray-tasks-per-actor 4`) each actor reached its first task 7.4 s (pseudo) and 7.6 s",
        "(eval) after its process started, the first result came after 9.3 s, and the steady rate was 5.75 q/s (pseudo) and 5.62",
        "(eval) against local threads' 3.38 and 3.21 (1.70x and 1.75x; two processes use both cores where the threads share one",
        "interpreter); the whole command took 14.8 s against threads' 12.6 (pseudo) and 12.5 (eval). With one actor per worker, 8",
        "actors: 13.9 s (pseudo) and 16.4 s (eval) to an actor's first task, first results after 18-22 s, steady 3.95 and 4.26 q/s",
        "(1.17x and 1.33x threads), 26-29 s in all; 2 and 4 actors: 7.0 and 6.4 s to a first task. That is CPU, not compiling (the",
        "actors read the warm cache; tests/test_pseudo.py checks they use the command's folder): before its first task an actor",
        "starts Ray's worker (about 2 s of CPU here) and imports Ray Data, JAX and the pipeline (2.1 s alone in an actor, median of",
        "5; 2.85 s with ml_dtypes 0.7.0, whose import alone takes 1.0-1.6 s, hence `ml_dtypes<0.7` in pyproject.toml), and 8",
        "actors share 2 cores. So on few cores run about one actor per core with several tasks each when the backends wait on",
        "servers; on a node with a core per actor an actor starts in about 4 s. The 2026-12-23 rows were measured",
        "at load 19-24 (other jobs on the same two cores; actors at Ray's default nice 15 lost every core, 227 s to a first task,",
        "which is why `init_ray` now starts a local instance's workers at nice 0).",
        "",
        "**The head node of 32 actors on 8 nodes (on paper, from `benchmarks/head_node_load.py`).** Each result reaches the head as its",
        "record (about 1.3 KB of JSON) and its mask as PNG bytes, never the array: at PAP-12K's 11904x5952 a 0/255 mask PNG is 73-102 KB",
        "(objects of 0.5-8 % of the panorama, in one or eight pieces) against 70.9 MB as a bool array; the actor encodes it (4-7 s here",
        "on a loaded core, part of the actor's time per question). The head writes each result as one atomic mask file (fsynced,",
        "renamed) and one fsynced log line: 11 ms median per result on this machine's disk (p90 27 ms, load 20), so about 90 results/s.",
        "32 actors that each take t seconds per question (VLM routing, detector and SAM-2 on several views, back-projection at full",
        "resolution) send 32/t results/s: at t = 2 s (fast) 16/s, i.e. about 1.7 MB/s received and 32 fsyncs/s, under a fifth of what",
        "one head takes here; at t = 10 s, 3.2/s. The head is therefore not the limit, and workers writing the object folders is not",
        "needed at this scale; it would be on a file system whose fsync takes over about 30 ms (16 results/s x 2 fsyncs), where the",
        "actors should write the masks and the head only the fsynced log. Not measured: a shared file system, several machines.",
    ]
    replace_section(Path(__file__).with_name("RESULTS.md"), "<!-- engine -->", "\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--command", choices=["pseudo", "eval", "qa"], default="pseudo")
    ap.add_argument("--executor", choices=["local", "ray"], default="local")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--tasks-per-actor", type=int, default=1, help="Ray: tasks one actor runs at once (--ray-tasks-per-actor); workers / this actors")
    ap.add_argument("--panoramas", type=int, default=16, help="panoramas (two questions each)")
    ap.add_argument("--delay", type=float, default=1.0, help="seconds per request")
    ap.add_argument("--table", action="store_true", help="write the RESULTS.md section from the saved rows")
    args = ap.parse_args()
    table() if args.table else measure(args)


if __name__ == "__main__":
    main()
