"""Workers on other "hosts": each in a network namespace of its own, reaching the server over a veth pair
and a bridge, on private addresses this test creates and removes (issue 24).

A run across the namespaces ends with the same lineage as a loopback run of the same config, and a
namespace whose link is cut mid-run (ip link set down) loses nothing: the jobs it held expire, go back
to the queue and are evaluated once by another worker; when its link comes back, the results it
finished meanwhile are refused, so none is stored twice. Where namespaces cannot be made (not root, no
`ip`, or the kernel refuses: EPERM in an unprivileged container), the test is skipped with the reason.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from service_helpers import (
    ROOT,
    TINY,
    Server,
    assert_each_evaluated_once,
    lineage_table,
    rows,
    start_worker,
    stop_process,
    wait_until,
)

CONFIG = TINY | {"seed": 11}
LEASE_S = 2.0
# what `ip` answers where the kernel or the container refuses to make the network
CANNOT = ("Operation not permitted", "Permission denied", "not supported", "Unknown device type")


class NamespacesUnavailable(Exception):
    """The kernel or the container will not let this test make network namespaces."""


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        message = f"`ip {' '.join(args)}`: {done.stderr.strip()}"
        if any(word in done.stderr for word in CANNOT):
            raise NamespacesUnavailable(message)
        raise RuntimeError(message)


def _free_subnet() -> ipaddress.IPv4Network:
    """A /24 in 10.213.0.0/16 that no interface of this machine uses (another test may hold one)."""
    used = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, timeout=30).stdout
    start = os.getpid() % 250
    for k in range(250):
        third = (start + k) % 250 + 1
        if f" 10.213.{third}." not in used:
            return ipaddress.ip_network(f"10.213.{third}.0/24")
    raise RuntimeError("no free 10.213.x.0/24")


@dataclass
class Network:
    """A bridge on this host with the server's address, and namespaces each plugged into it by a veth pair."""

    prefix: str
    subnet: ipaddress.IPv4Network
    namespaces: list[str] = field(default_factory=list)

    @property
    def bridge(self) -> str:
        return f"{self.prefix}br"

    @property
    def host(self) -> str:
        return str(self.subnet.network_address + 1)

    def add(self, n: int) -> str:
        """Namespace `n` with address .(10+n), its veth's far end in the bridge; returns its name."""
        ns, inside, outside = f"{self.prefix}ns{n}", f"{self.prefix}n{n}", f"{self.prefix}h{n}"
        _ip("netns", "add", ns)
        self.namespaces.append(ns)
        _ip("link", "add", outside, "type", "veth", "peer", "name", inside)
        _ip("link", "set", inside, "netns", ns)
        _ip("link", "set", outside, "master", self.bridge)
        _ip("link", "set", outside, "up")
        _ip("-n", ns, "addr", "add", f"{self.subnet.network_address + 10 + n}/{self.subnet.prefixlen}", "dev", inside)
        _ip("-n", ns, "link", "set", inside, "up")
        _ip("-n", ns, "link", "set", "lo", "up")
        return ns

    def cut(self, n: int) -> None:
        """Take namespace `n`'s link down, as a cable pulled or a host gone off the network."""
        _ip("-n", self.namespaces[n], "link", "set", f"{self.prefix}n{n}", "down")

    def restore(self, n: int) -> None:
        """Bring namespace `n`'s link back up: the host is back on the network."""
        _ip("-n", self.namespaces[n], "link", "set", f"{self.prefix}n{n}", "up")

    def can_reach(self, ns: str, host: str, port: int) -> bool:
        """Whether a TCP connection from namespace `ns` to host:port opens (bash's /dev/tcp, no Python start)."""
        done = subprocess.run(["ip", "netns", "exec", ns, "bash", "-c", f"exec 3<>/dev/tcp/{host}/{port}"],
                              capture_output=True, timeout=30)
        return done.returncode == 0

    def remove(self) -> None:
        """Delete everything made, whatever state it is in: processes left in a namespace first."""
        for ns in self.namespaces:
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=30).stdout
            for pid in pids.split():
                try:
                    os.kill(int(pid), 9)  # started by this test inside its own namespace
                except ProcessLookupError:
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)
        for n in range(len(self.namespaces)):  # the namespace's end took its pair with it; in case it did not
            subprocess.run(["ip", "link", "del", f"{self.prefix}h{n}"], capture_output=True, timeout=30)
        subprocess.run(["ip", "link", "del", self.bridge], capture_output=True, timeout=30)


def _why_not() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux's"
    if os.geteuid() != 0:
        return "making network namespaces needs root (ip netns add); run as root to test workers across hosts"
    if shutil.which("ip") is None:
        return "no `ip` command (Debian's iproute2; .ci/run installs it)"
    return None


@pytest.fixture
def network() -> Iterator[Network]:
    """Two namespaces on a bridge; removed after the test, failed or not. Skips where they cannot be made."""
    if reason := _why_not():
        pytest.skip(reason)
    net = Network(prefix=f"vx{os.getpid() % 100000}", subnet=_free_subnet())
    try:
        try:
            _ip("link", "add", net.bridge, "type", "bridge", "forward_delay", "0")
            _ip("addr", "add", f"{net.host}/{net.subnet.prefixlen}", "dev", net.bridge)
            _ip("link", "set", net.bridge, "up")
            net.add(0)
            net.add(1)
        except NamespacesUnavailable as exc:
            pytest.skip(f"network namespaces cannot be made here: {exc}")
        yield net
    finally:
        net.remove()
        leftover = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, timeout=30).stdout
        assert net.prefix + "br" not in leftover and f"{net.prefix}h" not in leftover


class RemoteServer(Server):
    """`voxevo serve` bound to the bridge's address with a token, as a server on another host is."""

    def __init__(self, db: Path, host: str, token: str) -> None:
        super().__init__(db, lease_s=LEASE_S)
        self.host, self.token = host, token

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> RemoteServer:
        cmd = [sys.executable, "-m", "voxevo", "serve", "--db", str(self.db), "--host", self.host,
               "--port", str(self.port), "--lease-s", str(self.lease_s)]
        env = dict(os.environ, PYTHONPATH=str(ROOT), VOXEVO_SWEEP_S="0.2", VOXEVO_TOKEN=self.token)
        with self.log.open("a") as out:
            self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=out)
        wait_until(self._healthy, 60, "server start")
        return self

    def submit(self, config: dict) -> int:
        answer = httpx.post(self.url + "/runs", json={"config": config}, timeout=60.0,
                            headers={"Authorization": f"Bearer {self.token}"})
        assert answer.status_code == 201, answer.text
        return answer.json()["id"]


def _worker_in(ns: str, server: RemoteServer, log: Path, fake_eval_s: float) -> subprocess.Popen:
    """`voxevo worker` inside namespace `ns` (ip netns exec execs it: its pid is the worker's), token
    from the environment as deploy/'s launchers pass it."""
    cmd = ["ip", "netns", "exec", ns, sys.executable, "-m", "voxevo", "worker", "--server", server.url,
           "--processes", "1", "--batch", "2", "--fake-eval", str(fake_eval_s)]
    env = dict(os.environ, PYTHONPATH=str(ROOT), VOXEVO_TOKEN=server.token)
    with log.open("a") as out:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=out)


def _leased_to(db: Path, pid: int) -> list[int]:
    """The jobs leased now to worker process `pid` (a worker's id ends in -PID)."""
    leased = rows(db, "SELECT id, worker_id FROM job WHERE status = 'leased' ORDER BY id")
    return [job for job, worker in leased if (worker or "").endswith(f"-{pid}")]


def test_workers_across_namespaces_match_loopback_and_a_cut_namespace_loses_nothing(tmp_path, cleanup, network):
    # the reference: the same config on loopback, one worker
    loop = Server(tmp_path / "loopback.sqlite", lease_s=30).start()
    cleanup.append(loop)
    cleanup.append(start_worker(loop.url, tmp_path / "loopback.log", batch=2, fake_eval_s=0.01))
    loop_run = loop.submit(CONFIG)

    server = RemoteServer(tmp_path / "hosts.sqlite", network.host, secrets.token_hex(16)).start()
    cleanup.append(server)
    # the namespaces are other hosts: the bridge's address answers, this host's loopback does not
    assert network.can_reach(network.namespaces[0], network.host, server.port), (
        f"namespace 0 cannot open {server.url} over the bridge (a firewall on this host's INPUT chain?)")
    assert not network.can_reach(network.namespaces[0], "127.0.0.1", loop.port)

    run_id = server.submit(CONFIG)
    # namespace 1's worker is slow, so it still holds its batch when its link goes down
    doomed = _worker_in(network.namespaces[1], server, tmp_path / "ns1.log", fake_eval_s=3.0)
    cleanup.append(doomed)
    held = wait_until(lambda: _leased_to(server.db, doomed.pid), 60, "namespace 1's worker to hold jobs")
    network.cut(1)
    cleanup.append(_worker_in(network.namespaces[0], server, tmp_path / "ns0.log", fake_eval_s=0.02))

    assert server.wait_done(run_id, 90)["status"] == "done"
    assert loop.wait_done(loop_run, 90)["status"] == "done"
    db = server.db
    # nothing lost: every job done, every individual evaluated by exactly one finished job, none failed
    assert rows(db, "SELECT count(*) FROM job WHERE run_id = ? AND status != 'done'", run_id) == [(0,)]
    assert rows(db, "SELECT count(*) FROM individual WHERE run_id = ? AND status = 'failed'", run_id) == [(0,)]
    assert_each_evaluated_once(db, run_id)
    # the cut namespace's jobs ran out their lease and were evaluated again, elsewhere
    for job, worker, attempts in rows(db, f"SELECT id, worker_id, attempts FROM job WHERE id IN "
                                          f"({','.join('?' * len(held))})", *held):
        assert not (worker or "").endswith(f"-{doomed.pid}") and attempts >= 2, (job, worker, attempts)
    # and the lineage is the loopback run's
    lineage = lineage_table(db, run_id)
    assert lineage == lineage_table(loop.db, loop_run)

    # the cut host comes back with the results it finished meanwhile: refused, nothing stored twice
    network.restore(1)
    log = tmp_path / "ns1.log"
    wait_until(lambda: "results refused (lease lost" in log.read_text(), 30, "namespace 1's late report")
    assert_each_evaluated_once(db, run_id)
    assert lineage_table(db, run_id) == lineage
    stop_process(doomed, timeout_s=10)
