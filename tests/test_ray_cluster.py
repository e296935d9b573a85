"""`pap dataset pseudo` and `pap eval` on a Ray cluster the command did not start: two nodes on this machine, both on 127.0.0.1.

- the command joins the cluster through `--ray-address 127.0.0.1:PORT` (it dialled the machine's network
  address and retried for minutes before) and writes what the local executor writes;
- the worker node removed mid-run: the run still ends with every question once in the log, none errored, a
  mask for every label (pseudo, with one or two tasks per actor, and eval);
- an unreachable or wrong `--ray-address` ends in one line, exit 2, instead of Ray's retries;
- every node of the cluster, and of every instance the suite starts, is on loopback.

In a module of its own: the Ray instance of tests/test_pseudo.py must not be running here. CPU-heavy on a
small machine (three Ray nodes' processes and their actors): marked slow.
"""

import socket
import subprocess
import sys
import threading
import time

import pytest

from pap_agent.cli import main as cli_main
from pap_agent.files import read_jsonl
from tests.fake_server import FakeServer
from tests.latency_server import LatencyServer
from tests.test_pseudo import ROUTE, STANDINS, _files, _pseudo, inputs  # noqa: F401 - inputs is a fixture

pytestmark = pytest.mark.slow


def _alive_addresses(cluster) -> list[str]:
    return [n["NodeManagerAddress"] for n in cluster.global_state.node_table() if n["Alive"]]


@pytest.fixture(scope="module")
def cluster():
    """A head node and a worker node, one logical CPU each, both pinned to 127.0.0.1 (as `ray start --node-ip-address 127.0.0.1` would)."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1", "include_dashboard": False})
    c.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    yield c
    if ray.is_initialized():
        ray.shutdown()
    c.shutdown()


def _worker_node(cluster):
    """The worker node, started again if an earlier test removed it."""
    if not cluster.worker_nodes:
        cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    return next(iter(cluster.worker_nodes))


def _remove_when(cluster, node, log, lines: int, removed: list) -> threading.Thread:
    """Take ``node`` away once ``log`` holds ``lines`` lines (from another thread, while the command runs)."""

    def watch():
        deadline = time.time() + 600
        while time.time() < deadline and len(read_jsonl(log)) < lines:
            time.sleep(0.05)
        removed.append(len(read_jsonl(log)))
        cluster.remove_node(node)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def test_every_node_is_on_loopback(cluster):
    """Fails when a node of the test cluster (or the ray.init of the suite) binds to the machine's network address."""
    from pap_agent.executors import is_loopback

    _worker_node(cluster)
    addresses = _alive_addresses(cluster)
    assert len(addresses) == 2 and all(is_loopback(a) for a in addresses), addresses
    assert cluster.address.startswith("127.0.0.1:")


def test_without_an_address_the_command_starts_its_own_instance_beside_a_running_cluster(cluster):
    """ray.init(address=None) joins a cluster recorded on this machine; init_ray without an address starts its own."""
    import ray

    from pap_agent.executors import init_ray

    init_ray(num_cpus=1, log_to_driver=False)
    try:
        own = ray.get_runtime_context().gcs_address
        assert own != cluster.address and own.startswith("127.0.0.1:"), (own, cluster.address)
    finally:
        ray.shutdown()


def test_two_loopback_nodes_write_what_local_threads_write(inputs, cluster, tmp_path):  # noqa: F811
    import ray

    _worker_node(cluster)
    a, b = tmp_path / "local", tmp_path / "cluster"
    assert cli_main(_pseudo(inputs, a, "--workers", "2")) == 0
    assert cli_main(_pseudo(inputs, b, "--workers", "2", "--executor", "ray", "--ray-address", cluster.address)) == 0
    assert not ray.is_initialized()  # the command joined, then left; the cluster stays
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys() and [k for k in fa if fa[k] != fb[k]] == []
    assert len(fa[".pap_pseudo/results.jsonl"]) == 9


def _assert_once_each(log, run_dir, n: int) -> list[dict]:
    recs = read_jsonl(log)
    ids = [r["sample_id"] for r in recs]
    assert len(ids) == len(set(ids)) == n  # nothing lost, nothing doubled
    assert not [r for r in recs if r.get("errored")]
    assert all((run_dir / r["mask_file"]).is_file() for r in recs if r.get("mask_file"))
    return recs


@pytest.mark.parametrize("tasks_per_actor", [1, 2])
def test_pseudo_survives_losing_the_worker_node(inputs, cluster, tmp_path, tasks_per_actor):  # noqa: F811
    """Also with two tasks at once on each actor's threads (--ray-tasks-per-actor 2): the lost actor's tasks in flight rerun elsewhere."""
    server = LatencyServer(ROUTE, delay=1.0)
    out = tmp_path / "ds"
    http = ("--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0")
    log = out / ".pap_pseudo" / "results.jsonl"
    removed: list = []
    watcher = _remove_when(cluster, _worker_node(cluster), log, 2, removed)
    try:
        extra = ["--ray-tasks-per-actor", str(tasks_per_actor)] if tasks_per_actor > 1 else []
        workers = str(2 * tasks_per_actor)  # an actor on each node
        assert cli_main(_pseudo(inputs, out, "--workers", workers, "--executor", "ray", "--ray-address", cluster.address, *extra, vlm=http)) == 0
    finally:
        watcher.join(60)
        server.close()
    assert removed and removed[0] < 9, "the node should go in the middle of the run"
    assert len(_alive_addresses(cluster)) == 1
    recs = _assert_once_each(log, out / ".pap_pseudo", 9)
    labels = [r for r in recs if r["mask_file"]]
    assert len(labels) == 6 and all((out / r["scene_type"] / r["scene_id"] / r["object_dir"] / "mask.png").is_file() for r in labels)
    reference = tmp_path / "reference"
    assert cli_main(_pseudo(inputs, reference)) == 0
    masks = lambda d: {p.relative_to(d).as_posix(): p.read_bytes() for p in d.glob("*/*/*/mask.png")}  # noqa: E731
    assert masks(out) == masks(reference)


def test_eval_survives_losing_the_worker_node(inputs, cluster, tmp_path):  # noqa: F811
    labels = tmp_path / "labels"
    assert cli_main(_pseudo(inputs, labels)) == 0
    server = LatencyServer(ROUTE, delay=1.0)
    run = tmp_path / "run"
    removed: list = []
    watcher = _remove_when(cluster, _worker_node(cluster), run / "results.jsonl", 2, removed)
    try:
        argv = ["eval", str(labels), "--out", str(run), "--vlm-base-url", server.url, "--vlm-model", "m", "--vlm-retries", "0", *STANDINS]
        assert cli_main([*argv, "--workers", "2", "--executor", "ray", "--ray-address", cluster.address]) == 0
    finally:
        watcher.join(60)
        server.close()
    assert removed and removed[0] < 6
    recs = _assert_once_each(run / "results.jsonl", run, 6)  # the six labels are the samples
    assert all(r["iou"] == 1.0 for r in recs)  # each label scored against itself


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_address_ends_in_one_line(inputs, tmp_path):  # noqa: F811
    """Nothing listening: exit 2 and one line, in a fresh process (Ray retried for over ten minutes before)."""
    port = _free_port()
    cmd = [sys.executable, "-m", "pap_agent.cli", *_pseudo(inputs, tmp_path / "ds", "--executor", "ray", "--ray-address", f"127.0.0.1:{port}")]
    t0 = time.time()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)  # a hang fails here, not at Ray's retry limit
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.count("\n") == 1 and done.stderr.startswith(f"pap: error: --ray-address 127.0.0.1:{port}: cannot reach"), done.stderr[-2000:]
    assert not (tmp_path / "ds").exists()  # nothing ran
    print(f"unreachable address: exit 2 after {time.time() - t0:.1f} s (interpreter start included)")


def test_a_silent_port_or_a_web_server_is_not_a_ray_head(inputs, tmp_path, capsys):  # noqa: F811
    """A port that accepts but never answers ends after the probe's timeout; a web server at once; each in one line."""
    from pap_agent import executors

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(4)
    web = FakeServer()
    old = executors.PROBE_TIMEOUT_S
    try:
        executors.PROBE_TIMEOUT_S = 1.0
        for addr, words in [(f"127.0.0.1:{silent.getsockname()[1]}", "no answer"), (web.url.split("//")[1].split("/")[0], "not a Ray head"), ("nonsense", "expected HOST:PORT")]:
            capsys.readouterr()
            assert cli_main(_pseudo(inputs, tmp_path / "ds", "--executor", "ray", "--ray-address", addr)) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and err.startswith(f"pap: error: --ray-address {addr}: ") and words in err, err
    finally:
        executors.PROBE_TIMEOUT_S = old
        silent.close()
        web.close()
