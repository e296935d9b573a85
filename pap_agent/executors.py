"""Where the per-task work of ``pap eval`` and the data engine runs: threads here, or a Ray actor pool.

``pap eval``, ``pap dataset pseudo`` and ``pap dataset qa`` hand an executor the same three things:

- ``tasks``: the work list (samples, (panorama, question) pairs, or panoramas);
- ``setup``: a picklable ``() -> compute`` called once per worker *process*
  (once here for the local executor, whose threads share what it builds; once
  in every Ray actor, so each actor builds its own backends);
- ``on_result(task, result)``: called in *this* process for every finished
  task, which is where the fsynced logs are written. Results never leave
  through another path, so both executors write the same files and a crashed
  job resumes from its log like any other.

:class:`ExecutorSpec` says which executor and how many workers;
:func:`run_tasks` runs them. The Ray executor feeds the work list to Ray Data
(``ray.data.from_items`` with one task per block, so tasks are spread over the
actors and each result reaches the driver as soon as it is done) and maps it
with ``map_batches`` over a callable class in an actor pool of ``workers``
actors (``concurrency``), each asking for ``gpus_per_worker`` GPUs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import pickle
import queue
import threading
from typing import Callable, Literal, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "ray")
IN_PROCESS_KINDS = ("qwen", "rex-omni", "owlv2", "grounding-dino", "sam", "sam2")
"""Backend kinds that load a model into the worker's process (they want a GPU on a cluster)."""


@dataclasses.dataclass(frozen=True)
class ExecutorSpec:
    """Which executor runs the tasks, and with how many workers.

    Attributes:
      kind: ``"local"`` (threads in this process; what ``--workers`` always
        meant) or ``"ray"`` (an actor pool of Ray Data).
      workers: threads, or Ray actors (``concurrency``).
      address: the Ray cluster (``ray.init(address=...)``); None starts a local
        instance with enough logical CPUs for the pool (or uses the one this
        process already started).
      gpus_per_worker: ``num_gpus`` of each Ray actor.
      cpus_per_worker: ``num_cpus`` of each Ray actor.
    """

    kind: Literal["local", "ray"] = "local"
    workers: int = 1
    address: str | None = None
    gpus_per_worker: float = 0.0
    cpus_per_worker: float = 1.0

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.kind!r}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.gpus_per_worker < 0 or self.cpus_per_worker < 0:
            raise ValueError("gpus_per_worker and cpus_per_worker must be >= 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def has_in_process_model(backends: dict) -> bool:
    """True when a backend of the run's record (:func:`~pap_agent.preflight.describe_backends`) loads a model in process."""
    return any((b or {}).get("kind") in IN_PROCESS_KINDS for b in backends.values())


def gpus_per_worker(backends: dict, device: str | None) -> float:
    """GPUs one worker needs: 1 when a backend loads a model in process and ``device`` is not ``cpu``/``mps``, else 0."""
    if device and device.split(":")[0] in ("cpu", "mps"):
        return 0.0
    return 1.0 if has_in_process_model(backends) else 0.0


class PerProcess:
    """A callable built by ``build()`` on first use in each process; it pickles as ``build`` alone.

    Wrap a backend factory in it for Ray: every actor then loads its own
    models (or opens its own HTTP clients) instead of receiving the driver's.
    """

    def __init__(self, build: Callable[[], Callable]):
        self.build = build
        self._made: Callable | None = None
        self._lock = threading.Lock()

    def get(self) -> Callable:
        """What ``build()`` returned in this process (built now if needed)."""
        with self._lock:
            if self._made is None:
                self._made = self.build()
            return self._made

    def __call__(self, *args, **kwargs):
        return self.get()(*args, **kwargs)

    def __getstate__(self) -> dict:
        return dict(build=self.build)

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["build"])


def add_executor_flags(p) -> None:
    """``--executor``, ``--ray-address``, ``--ray-gpus-per-worker``, ``--ray-cpus-per-worker`` on an argparse parser."""
    from .preflight import positive_float

    g = p.add_argument_group("executor")
    g.add_argument("--executor", choices=EXECUTORS, default="local", help="local: --workers threads in this process (default); ray: an actor pool of --workers actors on Ray Data, each with its own backends")
    g.add_argument("--ray-address", help="Ray cluster to join (e.g. ray://head:10001 or auto; default: a local Ray instance)")
    g.add_argument("--ray-gpus-per-worker", type=float, help="GPUs per Ray actor (default: 1 when an in-process model runs on a GPU, else 0)")
    g.add_argument("--ray-cpus-per-worker", type=positive_float, default=1.0, help="CPUs per Ray actor (default: 1)")


def executor_from_args(args, backends: dict) -> ExecutorSpec:
    """The :class:`ExecutorSpec` of parsed executor flags; ``backends`` decides the default GPUs per actor.

    Raises:
      ArgError: a Ray flag without ``--executor ray``, a negative GPU count, or Ray not installed.
    """
    from .preflight import ArgError

    if args.executor != "ray":
        if args.ray_address or args.ray_gpus_per_worker is not None:
            raise ArgError("--ray-address and --ray-gpus-per-worker need --executor ray")
        return ExecutorSpec("local", args.workers)
    if args.ray_gpus_per_worker is not None and args.ray_gpus_per_worker < 0:
        raise ArgError(f"--ray-gpus-per-worker {args.ray_gpus_per_worker}: must be >= 0")
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ArgError("--executor ray needs Ray: pip install 'panogeo[ray]'") from None
    gpus = args.ray_gpus_per_worker if args.ray_gpus_per_worker is not None else gpus_per_worker(backends, args.device)
    return ExecutorSpec("ray", args.workers, args.ray_address, gpus, args.ray_cpus_per_worker)


def run_tasks(tasks: Sequence[T], setup: Callable[[], Callable[[T], R]], on_result: Callable[[T, R], None], spec: ExecutorSpec, stop: threading.Event | None = None) -> None:
    """Compute every task and hand each result to ``on_result`` in this process.

    Args:
      tasks: the work list (picklable for Ray).
      setup: ``() -> compute``; ``compute(task) -> result`` must not raise for a
        task's own failures (return them as results). Picklable for Ray
        (cloudpickle: closures are fine, loaded models are not: build them inside).
      on_result: writes a result; called from worker threads by the local
        executor (make it thread-safe), from this thread by Ray.
      spec: the executor.
      stop: once set, no new result is handed over and no new task started.

    Raises:
      KeyboardInterrupt: after the tasks in flight of the local executor are
        written (Ray's are dropped; a resumed run redoes them).
      Exception: ``on_result`` raised (e.g. the disk is full), or a Ray actor
        failed to start (its backends could not be built).
    """
    stop = stop or threading.Event()
    if not tasks:
        return
    if spec.kind == "ray":
        _run_ray(tasks, setup, on_result, spec, stop)
        return
    compute = setup()

    def work(task: T) -> None:
        on_result(task, compute(task))

    if spec.workers <= 1:
        for t in tasks:
            if stop.is_set():
                break
            work(t)
    else:
        run_threads(work, tasks, spec.workers, stop)


def run_threads(work: Callable[[T], None], todo: Sequence[T], workers: int, stop: threading.Event) -> None:
    """``work`` over ``todo`` on ``workers`` threads.

    Ctrl-C in the main thread stops the threads taking new tasks and waits
    for the tasks in flight (their results are written: nothing is lost);
    a second Ctrl-C stops waiting.
    """
    q: queue.SimpleQueue = queue.SimpleQueue()
    for s in todo:
        q.put(s)
    crashes: list[BaseException] = []
    n = min(workers, max(1, len(todo)))
    finished = [threading.Event() for _ in range(n)]  # not Thread.is_alive(): an interrupted join() can leave it wrong

    def loop(i: int) -> None:
        try:
            while not stop.is_set():
                try:
                    s = q.get_nowait()
                except queue.Empty:
                    return
                try:
                    work(s)
                except BaseException as e:  # noqa: BLE001 - e.g. the disk is full: stop the run, re-raised below
                    crashes.append(e)
                    stop.set()
                    return
        finally:
            finished[i].set()

    threads = [threading.Thread(target=loop, args=(i,), daemon=True, name=f"pap-worker-{i}") for i in range(n)]
    for t in threads:
        t.start()

    def wait_all() -> None:
        for ev in finished:
            while not ev.wait(0.2):
                pass
        for t in threads:  # past their last task: let them end before the interpreter does
            t.join(5.0)

    try:
        wait_all()
    except KeyboardInterrupt:
        stop.set()
        wait_all()  # the tasks in flight finish and are written; a second Ctrl-C ends the wait
        raise
    if crashes:
        raise crashes[0]


class _RayWorker:
    """The callable class of the actor pool: builds ``compute`` once per actor, then maps batches of pickled tasks."""

    def __init__(self, setup_blob: bytes, compilation_cache: str | None = None):
        from ray import cloudpickle

        if compilation_cache:  # the driver's persistent JAX cache: an actor's first kernels are read, not compiled
            import panogeo

            panogeo.enable_compilation_cache(compilation_cache)
        self.compute = cloudpickle.loads(setup_blob)()

    def __call__(self, batch: dict) -> dict:
        from ray import cloudpickle
        import numpy as np

        results = [cloudpickle.dumps(self.compute(pickle.loads(blob))) for blob in batch["task"]]
        return {"index": np.asarray(batch["index"]), "result": np.array(results, dtype=object)}


def _compilation_cache() -> str | None:
    """The folder of this process's persistent JAX compilation cache (None when off): the actors use it too."""
    import jax

    return jax.config.jax_compilation_cache_dir or None


def _connect(spec: ExecutorSpec) -> bool:
    """Join the cluster (or start a local instance); True when this call started Ray (and must shut it down)."""
    import ray

    if ray.is_initialized():
        return False
    if spec.address:
        ray.init(address=spec.address, log_to_driver=False)
    else:  # logical CPUs: HTTP-bound actors mostly wait, so the pool may exceed the cores
        cpus = max(os.cpu_count() or 1, math.ceil(spec.workers * spec.cpus_per_worker))
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    return True


@contextlib.contextmanager
def ray_session(spec: ExecutorSpec):
    """Ray joined (or a local instance started) for the whole ``with`` block when ``spec.kind`` is ``"ray"``; nothing for ``"local"``.

    Every :func:`run_tasks` inside the block uses that connection, so a command with several steps
    on Ray (``pap dataset pseudo``'s QA step, then the pipeline) starts one instance, not one per
    step. An instance started here is shut down when the block ends; one already running is left.
    """
    if spec.kind != "ray":
        yield
        return
    import ray

    started = _connect(spec)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def _run_ray(tasks: Sequence[T], setup, on_result, spec: ExecutorSpec, stop: threading.Event) -> None:
    from ray import cloudpickle
    import ray

    with ray_session(spec):
        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False  # the command's own bar counts the results as they are written
        ctx.print_on_execution_start = False
        logging.getLogger("ray.data").setLevel(logging.WARNING)
        items = [{"index": i, "task": pickle.dumps(t)} for i, t in enumerate(tasks)]
        ds = ray.data.from_items(items, override_num_blocks=len(items))  # one task per block: spread, and streamed back one by one
        kwargs = dict(num_gpus=spec.gpus_per_worker) if spec.gpus_per_worker else {}
        out = ds.map_batches(
            _RayWorker, fn_constructor_args=(cloudpickle.dumps(setup), _compilation_cache()), batch_size=1, batch_format="numpy",
            concurrency=min(spec.workers, len(items)), num_cpus=spec.cpus_per_worker, **kwargs,
        )
        for row in out.iter_rows():
            if stop.is_set():
                break
            on_result(tasks[int(row["index"])], cloudpickle.loads(row["result"]))
