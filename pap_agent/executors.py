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

`ExecutorSpec` says which executor and how many workers;
`run_tasks` runs them. The Ray executor feeds the work list to Ray Data
(``ray.data.from_items`` with one task per block, so tasks are spread over the
actors and each result reaches the driver as soon as it is done) and maps it
with ``map_batches`` over a callable class in an actor pool of ``workers / tasks_per_actor``
actors, each asking for ``gpus_per_worker`` GPUs and running ``tasks_per_actor`` tasks at once on
threads that share its ``compute``, as the local executor's threads share theirs. Several tasks per
actor are for work that mostly waits (HTTP backends): an actor costs about 3-4 CPU-seconds to start
(Ray's worker, Ray Data, JAX, the pipeline), so 8 actors on 2 cores took 14-16 s to their first task,
2 actors of 4 tasks 7.4-7.6 s, at a higher steady rate (benchmarks/RESULTS.md, "engine").

On a cluster (``init_ray``): an address is checked with a bounded probe before Ray dials it
(``probe_ray_address``: nothing listening, or no gRPC server, ends in one line instead of Ray's
minutes of retries); a loopback address, or a local instance, keeps every Ray process on
127.0.0.1. Node loss is survived by configuration, not defaults: the pool autoscales between one
actor and ``workers`` (``ActorPoolStrategy(min_size=1, max_size=workers, initial_size=workers)``), so it shrinks to the capacity left
instead of waiting for a node that is gone; a lost actor is restarted (``max_restarts``) where
there is room and its task rerun (``max_task_retries``); and a result whose index was already
handed over is dropped, so a task Ray reran after its result arrived is never written twice.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import pickle
import queue
import socket
import threading
from typing import Callable, Literal, Sequence, TypeVar

from .preflight import is_loopback

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "ray")
LOOPBACK_IP = "127.0.0.1"
ACTOR_MAX_RESTARTS = 8
"""Restarts of one Ray actor after its process or node dies (Ray's ``max_restarts``); a creation failure is never restarted."""
TASK_MAX_RETRIES = 4
"""Reruns of one task whose actor died under it (Ray's ``max_task_retries``); a task's own failures are results, not retried."""
PROBE_TIMEOUT_S = 5.0
"""Seconds for each step of the address probe (TCP connect, then the server's first HTTP/2 frame)."""
IN_PROCESS_KINDS = ("qwen", "rex-omni", "owlv2", "grounding-dino", "sam", "sam2")
"""Backend kinds that load a model into the worker's process (they want a GPU on a cluster)."""


@dataclasses.dataclass(frozen=True)
class ExecutorSpec:
    """Which executor runs the tasks, and with how many workers.

    Attributes:
      kind: ``"local"`` (threads in this process; what ``--workers`` always
        meant) or ``"ray"`` (an actor pool of Ray Data).
      workers: tasks at once: threads, or Ray actors times ``tasks_per_actor``.
      address: the Ray cluster (``ray.init(address=...)``); None starts a local
        instance with enough logical CPUs for the pool (or uses the one this
        process already started).
      gpus_per_worker: ``num_gpus`` of each Ray actor.
      cpus_per_worker: ``num_cpus`` of each Ray actor.
      node_ip: this machine's address in the cluster (Ray's node IP); None:
        127.0.0.1 for a local instance or a loopback ``address``, else Ray's guess.
      tasks_per_actor: tasks one Ray actor runs at once, on threads sharing its backends
        (Ray Data's ``max_concurrent_calls_per_actor``); the pool has
        ``ceil(workers / tasks_per_actor)`` actors (`actors`).
    """

    kind: Literal["local", "ray"] = "local"
    workers: int = 1
    address: str | None = None
    gpus_per_worker: float = 0.0
    cpus_per_worker: float = 1.0
    node_ip: str | None = None
    tasks_per_actor: int = 1

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.kind!r}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.gpus_per_worker < 0 or self.cpus_per_worker < 0:
            raise ValueError("gpus_per_worker and cpus_per_worker must be >= 0")
        if self.tasks_per_actor < 1:
            raise ValueError(f"tasks_per_actor must be >= 1, got {self.tasks_per_actor}")

    @property
    def actors(self) -> int:
        """Ray actors of the pool: ``ceil(workers / tasks_per_actor)``."""
        return -(-self.workers // self.tasks_per_actor)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def has_in_process_model(backends: dict) -> bool:
    """True when a backend of the run's record (`describe_backends`) loads a model in process."""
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
    """``--executor``, ``--ray-address``, ``--ray-node-ip``, ``--ray-gpus-per-worker``, ``--ray-cpus-per-worker``, ``--ray-tasks-per-actor`` on an argparse parser."""
    from .preflight import positive_float, positive_int

    g = p.add_argument_group("executor")
    g.add_argument("--executor", choices=EXECUTORS, default="local", help="local: --workers threads in this process (default); ray: an actor pool on Ray Data of --workers actors (ceil(workers / --ray-tasks-per-actor)), each with its own backends")
    g.add_argument("--ray-address", help="Ray cluster to join: HOST:PORT of its head (GCS), ray://HOST:10001, or auto (default: a local Ray instance on 127.0.0.1); checked first, so an unreachable one ends in one line")
    g.add_argument("--ray-node-ip", help="this machine's address in the Ray cluster (ray start's --node-ip-address; default: 127.0.0.1 for a local instance or a loopback --ray-address, else Ray's guess)")
    g.add_argument("--ray-gpus-per-worker", type=float, help="GPUs per Ray actor (default: 1 when an in-process model runs on a GPU, else 0)")
    g.add_argument("--ray-cpus-per-worker", type=positive_float, default=1.0, help="CPUs per Ray actor (default: 1)")
    g.add_argument("--ray-tasks-per-actor", type=positive_int, help="tasks one Ray actor runs at once, on threads sharing its backends: --workers tasks on ceil(workers / this) actors (default: 1; for HTTP backends on few cores, e.g. 4: an actor costs 3-4 CPU-seconds to start)")


def executor_from_args(args, backends: dict) -> ExecutorSpec:
    """The `ExecutorSpec` of parsed executor flags; ``backends`` decides the default GPUs per actor.

    Raises:
      ArgError: a Ray flag without ``--executor ray``, a negative GPU count, or Ray not installed.
    """
    from .preflight import ArgError

    node_ip = getattr(args, "ray_node_ip", None)
    tasks = getattr(args, "ray_tasks_per_actor", None)
    if args.executor != "ray":
        if args.ray_address or args.ray_gpus_per_worker is not None:
            raise ArgError("--ray-address and --ray-gpus-per-worker need --executor ray")
        if node_ip:
            raise ArgError("--ray-node-ip needs --executor ray")
        if tasks is not None:
            raise ArgError("--ray-tasks-per-actor needs --executor ray")
        return ExecutorSpec("local", args.workers)
    if args.ray_gpus_per_worker is not None and args.ray_gpus_per_worker < 0:
        raise ArgError(f"--ray-gpus-per-worker {args.ray_gpus_per_worker}: must be >= 0")
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ArgError("--executor ray needs Ray: pip install 'panogeo[ray]'") from None
    if node_ip is not None and not node_ip.strip():
        raise ArgError("--ray-node-ip must not be empty")
    if args.ray_address:
        try:  # before any model loads: an unreachable cluster is one line, not Ray's minutes of retries
            probe_ray_address(args.ray_address)
        except ValueError as e:
            raise ArgError(f"--ray-address {args.ray_address}: {e}") from None
    gpus = args.ray_gpus_per_worker if args.ray_gpus_per_worker is not None else gpus_per_worker(backends, args.device)
    return ExecutorSpec("ray", args.workers, args.ray_address, gpus, args.ray_cpus_per_worker, node_ip, tasks or 1)


def ray_host_port(address: str) -> tuple[str, int]:
    """``(host, port)`` of a Ray address: ``HOST:PORT``, ``ray://HOST:PORT`` or ``auto`` (``$RAY_ADDRESS``, else the cluster ``ray start`` started here).

    Raises:
      ValueError: a malformed address, or ``auto`` with no cluster to find.
    """
    addr = address.strip()
    if addr == "auto":
        from ray._private import services

        found = services.get_ray_address_from_environment("auto", None)
        if not found:
            raise ValueError("no Ray cluster found on this machine (RAY_ADDRESS is unset and 'ray start' recorded none)")
        addr = found
    if addr.startswith("ray://"):
        addr = addr[len("ray://"):]
    host, sep, port = addr.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError("expected HOST:PORT (the head's GCS port, 6379 by default), ray://HOST:PORT or auto")
    return host.strip("[]"), int(port)


def probe_ray_address(address: str, timeout: float | None = None) -> tuple[str, int]:
    """Check within about ``2 * timeout`` seconds (default ``PROBE_TIMEOUT_S``) that a gRPC server (a Ray head's GCS or Ray Client server) answers at ``address``.

    Ray itself retries an unreachable or wrong address for minutes; this
    connects, sends the HTTP/2 client preface and waits for the server's first
    frame, which a gRPC server sends at once and nothing else does.

    Returns:
      ``(host, port)`` of the address (``ray_host_port``).

    Raises:
      ValueError: a malformed address, nothing listening, or not a gRPC server (one line).
    """
    host, port = ray_host_port(address)
    timeout = PROBE_TIMEOUT_S if timeout is None else timeout
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            s.settimeout(timeout)
            s.sendall(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")  # preface + an empty SETTINGS frame
            head = b""
            while len(head) < 9:
                chunk = s.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise ValueError(f"no answer from {host}:{port} within {timeout:g} s (is the Ray head running, and is this its GCS port?)") from None
    except OSError as e:
        raise ValueError(f"cannot reach {host}:{port} ({e.strerror or e}); start the head with 'ray start --head' or give its address") from None
    if len(head) < 9 or head[3] != 0x04:  # the server's SETTINGS frame
        raise ValueError(f"{host}:{port} answers but is not a Ray head (no gRPC server there); give the GCS port that 'ray start --head' printed")
    return host, port


@contextlib.contextmanager
def _loopback_kept():
    """Ray as it is, except that it keeps a loopback address given to it.

    Ray 2.61's ``ray.init`` replaces 127.0.0.1 in both ``address`` and
    ``_node_ip_address`` by its guess of this machine's network address
    (``ray._private.services.resolve_ip_for_localhost``), so a driver dials a
    loopback head at an address it does not listen on (and retries for
    minutes), and a local instance binds to the network address. Kept only
    for the ``ray.init`` call.
    """
    from ray._private import services

    real = services.resolve_ip_for_localhost
    services.resolve_ip_for_localhost = lambda host: host if is_loopback(host) else real(host)
    try:
        yield
    finally:
        services.resolve_ip_for_localhost = real


def init_ray(address: str | None = None, node_ip: str | None = None, **kwargs) -> None:
    """``ray.init`` on loopback unless told otherwise: a local instance, or the cluster at ``address``.

    Args:
      address: None starts a local instance; else the cluster to join (probed
        first, ``probe_ray_address``).
      node_ip: this machine's node IP; None: 127.0.0.1 for a local instance or
        a loopback ``address``, else Ray's guess (a machine of a real cluster).
      **kwargs: more ``ray.init`` arguments (``num_cpus``, ``log_to_driver``...);
        for a local instance ``include_dashboard`` defaults to False and
        ``_system_config`` to ``{"worker_niceness": 0}`` (Ray's default is 15).

    Raises:
      ValueError: ``address`` is unreachable or not a Ray head (one line).
    """
    import ray

    client = bool(address) and address.strip().startswith("ray://")
    if address:
        host, _ = probe_ray_address(address)
        if node_ip is None and is_loopback(host):
            node_ip = LOOPBACK_IP
    elif node_ip is None:
        node_ip = LOOPBACK_IP
    if node_ip is not None and not client:  # a Ray Client driver has no node of its own
        kwargs["_node_ip_address"] = node_ip
    if not address:
        kwargs.setdefault("include_dashboard", False)
        # Ray starts its workers at nice 15 (worker_niceness); the actors of a local instance do the work the
        # command's own threads would do, so they run at the driver's priority instead of losing every core to it.
        kwargs.setdefault("_system_config", {"worker_niceness": 0})
    with _loopback_kept():
        try:
            # "local": a new instance even where a cluster started on this machine (``ray start``, another
            # process's Cluster) is recorded in /tmp/ray, which ray.init(address=None) would join instead.
            ray.init(address=address or "local", **kwargs)
        except ConnectionError as e:
            raise ValueError(f"Ray did not connect to {address}: {e}") from None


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
    """The callable class of the actor pool: builds ``compute`` once per actor, then maps batches of pickled tasks (on several threads at once with ``tasks_per_actor > 1``)."""

    def __init__(self, setup_blob: bytes, compilation_cache: str | None = None):
        import time

        import psutil  # a dependency of Ray
        from ray import cloudpickle

        # When this actor's process started, was ready, and began its first task (the driver logs the spread).
        self.timeline = dict(pid=os.getpid(), process_started=psutil.Process().create_time(), init_started=time.time())
        if compilation_cache:  # the driver's persistent JAX cache: an actor's first kernels are read, not compiled
            import panogeo

            panogeo.enable_compilation_cache(compilation_cache)
        self.compute = cloudpickle.loads(setup_blob)()
        self.timeline["ready"] = time.time()
        self._first_lock = threading.Lock()  # the actor's threads: one of them reports its timeline

    def __call__(self, batch: dict) -> dict:
        import json
        import time

        from ray import cloudpickle
        import numpy as np

        with self._first_lock:
            first = "task_started" not in self.timeline
            if first:
                self.timeline["task_started"] = time.time()
        results = [cloudpickle.dumps(self.compute(pickle.loads(blob))) for blob in batch["task"]]
        actor = [json.dumps(self.timeline) if first and i == 0 else "" for i in range(len(results))]
        return {"index": np.asarray(batch["index"]), "result": np.array(results, dtype=object), "actor": np.array(actor, dtype=object)}


def actor_start_summary(timelines: Sequence[dict]) -> dict:
    """Seconds from each actor's process start to its first task (``ready_s``: to the end of its setup); max and median over ``timelines``."""
    import statistics

    first = [t["task_started"] - t["process_started"] for t in timelines]
    ready = [t["ready"] - t["process_started"] for t in timelines]
    return dict(actors=len(timelines), first_task_s_max=round(max(first), 2), first_task_s_median=round(statistics.median(first), 2), ready_s_max=round(max(ready), 2))


def _compilation_cache() -> str | None:
    """The folder of this process's persistent JAX compilation cache (None when off): the actors use it too."""
    import jax

    return jax.config.jax_compilation_cache_dir or None


def _connect(spec: ExecutorSpec) -> bool:
    """Join the cluster (or start a local instance); True when this call started Ray (and must shut it down)."""
    import ray

    from .preflight import ArgError

    if ray.is_initialized():
        return False
    try:
        if spec.address:
            init_ray(spec.address, spec.node_ip, log_to_driver=False)
        else:  # logical CPUs: HTTP-bound actors mostly wait, so the pool may exceed the cores
            cpus = max(os.cpu_count() or 1, math.ceil(spec.workers * spec.cpus_per_worker))
            init_ray(None, spec.node_ip, num_cpus=cpus, log_to_driver=False)
    except ValueError as e:
        raise ArgError(f"--ray-address {spec.address}: {e}" if spec.address else f"--executor ray: {e}") from None
    return True


@contextlib.contextmanager
def ray_session(spec: ExecutorSpec):
    """Ray joined (or a local instance started) for the whole ``with`` block when ``spec.kind`` is ``"ray"``; nothing for ``"local"``.

    Every `run_tasks` inside the block uses that connection, so a command with several steps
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
        k = min(spec.tasks_per_actor, len(items))
        n = min(spec.actors, -(-len(items) // k))
        # k tasks at once per actor, on threads sharing its compute (Ray Data's true multi-threading)
        threads = dict(max_concurrent_calls_per_actor=k, enable_true_multi_threading=True) if k > 1 else {}
        out = ds.map_batches(
            _RayWorker, fn_constructor_args=(cloudpickle.dumps(setup), _compilation_cache()), batch_size=1, batch_format="numpy",
            # all n start, and the pool shrinks to what a cluster that lost a node still holds; one task
            # queued behind the k running ones, so an actor never waits for work and a lost one strands few
            compute=ray.data.ActorPoolStrategy(min_size=1, max_size=n, initial_size=n, max_tasks_in_flight_per_actor=k + 1, **threads),
            num_cpus=spec.cpus_per_worker,
            max_restarts=ACTOR_MAX_RESTARTS, max_task_retries=TASK_MAX_RETRIES, **kwargs,
        )
        seen: set[int] = set()
        timelines: list[dict] = []
        for row in out.iter_rows():
            if stop.is_set():
                break
            if row["actor"]:
                timelines.append(json.loads(row["actor"]))
            i = int(row["index"])
            if i in seen:  # a task Ray reran after its first result came back: written once
                continue
            seen.add(i)
            on_result(tasks[i], cloudpickle.loads(row["result"]))
        if timelines:
            logging.getLogger(__name__).info("ray actors: %s", json.dumps(actor_start_summary(timelines)))
