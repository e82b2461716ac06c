"""A real Ray cluster on this machine's loopback for the tests and the executor benchmark.

:class:`LoopbackCluster` starts a head node and more worker nodes (each its own ``raylet``,
object store and worker processes, all joined to the head's GCS over TCP on 127.0.0.1) with token
authentication (a token of its own in its directory, not ``~/.ray``), no dashboard and usage
stats off. Every process it starts carries a marker in its environment, so :meth:`stop` ends
exactly those (never another user's Ray) and can say whether any was left behind.

Why ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: on Linux, Ray (2.61) replaces a loopback node
address (``--node-ip-address=127.0.0.1``, ``ray.init(address="127.0.0.1:...")``) by the
machine's outward address (``services.resolve_ip_for_localhost``) and its servers then listen on
every interface. With that variable at 0 Ray's node address is 127.0.0.1 and its gRPC servers
listen on loopback only; its one other effect is that ``ray start --address`` refuses to start a
worker node, so worker nodes are added with ``ray.cluster_utils.Cluster.add_node``, which
starts the same raylet binary in the same way.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import secrets
import shutil
import signal
import tempfile
import time
import uuid
from pathlib import Path

import psutil

MARK_ENV = "DEXFORGE_RAY_TEST_MARK"

__all__ = ["LoopbackCluster", "MARK_ENV", "ray_env"]


def ray_env(token_path: Path, temp_root: str | Path | None = None) -> dict[str, str]:
    """The environment a process on this cluster needs (drivers too). ``temp_root``: Ray's
    temp root (``RAY_TMPDIR``; Ray uses ``<root>/ray``), None: Ray's default ``/tmp``."""
    env = {
        "RAY_AUTH_TOKEN_PATH": str(token_path),
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # node address 127.0.0.1 (module docstring)
    }
    if temp_root is not None:
        env["RAY_TMPDIR"] = str(temp_root)
    return env


class LoopbackCluster:
    """A head node plus ``nodes - 1`` worker nodes, ``cpus`` CPUs each, on 127.0.0.1."""

    def __init__(self, root: Path, nodes: int = 2, cpus: int = 1):
        self.root = Path(root)
        self.nodes = nodes
        self.cpus = cpus
        self.mark = uuid.uuid4().hex
        self.token = self.root / "auth_token"
        self._saved: dict[str, str | None] = {}
        self.cluster = None
        self.workers: list = []
        self._temp = ""

    @property
    def address(self) -> str:
        return self.cluster.address

    def env(self) -> dict[str, str]:
        """The environment of a driver subprocess: ours plus the cluster's address and mark."""
        return {
            **os.environ,
            **ray_env(self.token, self._temp),
            "RAY_ADDRESS": self.address,
            MARK_ENV: self.mark,
        }

    def start(self) -> LoopbackCluster:
        self.root.mkdir(parents=True, exist_ok=True)
        # Ray's sockets live under its temp dir: a short path (AF_UNIX paths: < 108 bytes)
        self._temp = tempfile.mkdtemp(prefix="dxray-", dir="/tmp")
        # Ray's temp root too (RAY_TMPDIR): Cluster writes the head's address to
        # <root>/ray/ray_current_cluster, which on a fresh machine (no /tmp/ray) fails, and
        # which would otherwise redirect another Ray user's ray.init() on this machine
        Path(self._temp, "ray").mkdir()
        self.token.write_text(secrets.token_hex(32) + "\n")
        self.token.chmod(0o600)
        for k, v in ray_env(self.token, self._temp).items():
            self._saved[k] = os.environ.get(k)
            os.environ[k] = v
        import ray
        from ray._private import ray_constants
        from ray.cluster_utils import Cluster

        if ray_constants.ENABLE_RAY_CLUSTER:
            raise RuntimeError("ray was imported before RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0")
        args = dict(node_ip_address="127.0.0.1", num_cpus=self.cpus, include_dashboard=False)
        try:
            with self._marked():
                self.cluster = Cluster(
                    initialize_head=True,
                    head_node_args={**args, "temp_dir": self._temp},
                    shutdown_at_exit=True,
                )
                for _ in range(self.nodes - 1):
                    self.workers.append(self.cluster.add_node(**args))
            self.cluster.wait_for_nodes()
        except BaseException:
            self.stop()  # a failed start leaves no process, temp dir or environment behind
            raise
        assert not ray.is_initialized()
        return self

    @contextlib.contextmanager
    def _marked(self):
        """The mark in this process's environment only while Ray's node processes start (they
        and their workers inherit it), not for other children of this process."""
        os.environ[MARK_ENV] = self.mark
        try:
            yield
        finally:
            os.environ.pop(MARK_ENV, None)

    def add_node(self):
        with self._marked():
            node = self.cluster.add_node(
                node_ip_address="127.0.0.1", num_cpus=self.cpus, include_dashboard=False
            )
        self.cluster.wait_for_nodes()
        self.workers.append(node)
        return node

    def remove_node(self, node) -> None:
        """Loses a worker node at once (its raylet and workers killed, no graceful drain)."""
        self.cluster.remove_node(node, allow_graceful=False)
        self.workers.remove(node)

    def processes(self) -> list[psutil.Process]:
        """Every live process carrying this cluster's mark (drivers started with env())."""
        found = []
        for p in psutil.process_iter():
            if p.pid == os.getpid():
                continue
            try:
                if p.environ().get(MARK_ENV) == self.mark and p.status() != psutil.STATUS_ZOMBIE:
                    found.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
        return found

    def task_processes(self) -> list[psutil.Process]:
        """The Ray workers executing an item now (process title ``ray::_call``)."""
        out = []
        for p in self.processes():
            try:
                if p.cmdline()[:1] and p.cmdline()[0].startswith("ray::_call"):
                    out.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
        return out

    def listening(self) -> list[tuple[str, int, str]]:
        """(address, port, process name) of every TCP socket our processes listen on."""
        rows = []
        for p in self.processes():
            try:
                for c in p.net_connections(kind="inet"):
                    if c.status == psutil.CONN_LISTEN:
                        rows.append((c.laddr.ip, c.laddr.port, p.name()))
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
        return rows

    def stop(self) -> list[str]:
        """Shuts the cluster down, then ends (SIGKILL) any process of ours still alive;
        returns those leftovers (name and pid) so a test can fail on them."""
        if self.cluster is not None:
            self.cluster.shutdown()
        deadline = time.monotonic() + 30  # workers of a lost node notice it within seconds
        left = self.processes()
        while left and time.monotonic() < deadline:
            time.sleep(0.25)
            left = self.processes()
        leaked = []
        for p in left:
            try:
                leaked.append(f"{p.pid}: {' '.join(p.cmdline())[:160]}")
                p.send_signal(signal.SIGKILL)
            except psutil.NoSuchProcess:
                continue
        shutil.rmtree(self._temp, ignore_errors=True)
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return leaked


def is_loopback(ip: str) -> bool:
    """True for 127.0.0.0/8, ::1 and IPv4-mapped loopback (::ffff:127.0.0.1)."""
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return (mapped or addr).is_loopback
