"""``labels --backend ray --ray-address``: a job submitted to a real two-node Ray cluster (a head and a worker node
started here with their own temporary directory and ports) writes the same bytes as ``--backend local``."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

from dreamerad_data.commands.scenes import synth
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.shards import read_manifest

pytest.importorskip("ray")
RAY = Path(sys.executable).with_name("ray")


def _free_ports(n: int) -> list[int]:
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def _node(args: list[str], log: Path) -> subprocess.Popen:
    """``ray start ... --block`` in its own process group (stopped by that group, never by ``ray stop``)."""
    handle = open(log, "w")
    return subprocess.Popen([str(RAY), "start", "--block", "--disable-usage-stats", *args], stdout=handle,
                            stderr=subprocess.STDOUT, start_new_session=True, env={**os.environ, "RAY_ADDRESS": ""})


def _stop(nodes: list[subprocess.Popen]) -> None:
    """SIGTERM each node's process group (``ray start --block`` stops its processes), SIGKILL what is left after
    5 s; only the groups started here are signalled."""
    def alive(node: subprocess.Popen) -> bool:
        node.poll()  # reap the group leader, else its zombie keeps the group alive
        try:
            os.killpg(node.pid, 0)
        except ProcessLookupError:
            return False
        return True

    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        for node in nodes:
            if alive(node):
                os.killpg(node.pid, sig)
        deadline = time.monotonic() + wait_s
        while any(alive(node) for node in nodes) and time.monotonic() < deadline:
            time.sleep(0.2)


def _wait_for_nodes(address: str, count: int, timeout_s: float, nodes: list[subprocess.Popen], log: Path) -> None:
    code = (
        "import ray, sys\n"
        f"ray.init(address={address!r}, log_to_driver=False)\n"
        "print(sum(1 for n in ray.nodes() if n['Alive']))\n"
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(node.poll() is not None for node in nodes):
            raise AssertionError(f"a Ray node exited: {log.read_text()[-2000:]}")
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "RAY_ADDRESS": ""})
        if done.returncode == 0 and done.stdout.strip().splitlines()[-1:] == [str(count)]:
            return
        time.sleep(1.0)
    raise AssertionError(f"the Ray cluster at {address} did not show {count} nodes in {timeout_s} s")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    root = tmp_path_factory.mktemp("ray_cluster")
    temp_dir = Path("/tmp") / f"dreamerad-ray-{os.getpid()}"  # Ray's socket paths must stay short
    gcs, head_nm, head_om, worker_nm, worker_om = _free_ports(5)
    head = _node(["--head", f"--port={gcs}", "--num-cpus=1", f"--temp-dir={temp_dir}", "--include-dashboard=false",
                  f"--node-manager-port={head_nm}", f"--object-manager-port={head_om}"], root / "head.log")
    nodes = [head]
    try:
        address = f"127.0.0.1:{gcs}"
        _wait_for_nodes(address, 1, 45, nodes, root / "head.log")
        nodes.append(_node([f"--address={address}", "--num-cpus=1", f"--node-manager-port={worker_nm}",
                            f"--object-manager-port={worker_om}"], root / "worker.log"))
        _wait_for_nodes(address, 2, 45, nodes, root / "worker.log")
        yield address
    finally:
        _stop(nodes)
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_a_job_on_a_two_node_cluster_writes_the_bytes_of_the_local_backend(cluster, tmp_path):
    synth(8, 21, "train", tmp_path / "scenes", shard_size=4, progress=False)
    np.save(tmp_path / "vocab.npy", np.stack([s.inputs.human_future for s in read_scenes(tmp_path / "scenes")]))
    common = ["labels", "--scenes", str(tmp_path / "scenes"), "--vocab", str(tmp_path / "vocab.npy"), "--k", "8",
              "--shard-size", "2"]
    env = {**os.environ, "RAY_ADDRESS": ""}
    local = subprocess.run([sys.executable, "-m", "dreamerad", *common, "--out", str(tmp_path / "local"),
                            "--workers", "0"], capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=120)
    assert local.returncode == 0, local.stderr
    # the cluster's nodes share the inputs and the output as a file:// directory
    shared = ["labels", "--scenes", f"file://{tmp_path / 'scenes'}", *common[3:]]
    remote = subprocess.run([sys.executable, "-m", "dreamerad", *shared, "--out", f"file://{tmp_path / 'ray'}",
                             "--backend", "ray", "--ray-address", cluster, "--workers", "2"], capture_output=True,
                            text=True, cwd=REPO_ROOT, env=env, timeout=180)
    assert remote.returncode == 0, remote.stderr
    expected, got = read_manifest(tmp_path / "local"), read_manifest(tmp_path / "ray")
    assert got.complete and len(got.shards) == 4 and got.config == expected.config
    assert [(s.file, s.sha256) for s in got.shards] == [(s.file, s.sha256) for s in expected.shards]
    for s in expected.shards:
        assert (tmp_path / "ray" / s.file).read_bytes() == (tmp_path / "local" / s.file).read_bytes()
