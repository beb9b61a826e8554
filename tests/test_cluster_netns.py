"""The atlas on a real multi-host cluster: client, scheduler and two workers, each a host of
its own (a Linux network namespace), joined through veth pairs to a bridge.

The test makes the namespaces itself (it runs as root, as CI does) and gives them addresses
that exist only inside them; no namespace has a default route, so nothing outside them can be
reached. Every host has its own temporary directory, home and FMU cache: the workers get the
FMU from the client over the network, as on separate machines. One worker is killed mid-map;
the map must still equal the serial map to the bit.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from row_gate import kill_mid_map

from pvpdw_cosim.atlas.store import CREATED, TIMING, Store, load

HOSTS = ("client", "sched", "w0", "w1")
GRID = ["--grid", "l_T=0.1:0.4:7", "--grid", "R=0.26:0.34:4", "--fixed-transient"]
WAIT = 300.0   # an upper bound for an event on a loaded machine, never a pause
GATE = str(Path(__file__).with_name("row_gate.py"))   # each worker holds its 2nd row until SIGUSR1


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *args] if ns is None else ["ip", "netns", "exec", ns, "ip", *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


class Hosts:
    """Network namespaces `<tag>-<host>` on one bridge in `<tag>-hub`, host k at 10.<b>.<c>.k+1."""

    def __init__(self, tag: str, subnet: str) -> None:
        self.tag, self.subnet = tag, subnet
        self.made: list[str] = []

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{self.subnet}.{HOSTS.index(host) + 1}"

    def up(self) -> None:
        hub = self.ns("hub")
        self._add(hub)
        _ip("link", "add", "br0", "type", "bridge", ns=hub)
        _ip("link", "set", "br0", "up", ns=hub)
        for k, host in enumerate(HOSTS):
            ns, inner, outer = self.ns(host), f"{self.tag[:6]}h{k}", f"{self.tag[:6]}b{k}"
            self._add(ns)
            _ip("link", "add", inner, "type", "veth", "peer", "name", outer)
            _ip("link", "set", inner, "netns", ns)
            _ip("link", "set", outer, "netns", hub)
            _ip("link", "set", outer, "master", "br0", ns=hub)
            _ip("link", "set", outer, "up", ns=hub)
            _ip("link", "set", "lo", "up", ns=ns)
            _ip("addr", "add", f"{self.address(host)}/24", "dev", inner, ns=ns)
            _ip("link", "set", inner, "up", ns=ns)

    def _add(self, ns: str) -> None:
        _ip("netns", "add", ns)
        self.made.append(ns)

    def down(self) -> None:
        for ns in reversed(self.made):   # deleting a namespace deletes its veth ends too
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def popen(self, host: str, cmd: list[str], home: Path, **kw) -> subprocess.Popen:
        """Run `cmd` on `host` with a home, temporary directory and FMU cache of its own."""
        for d in ("tmp", "cache"):
            (home / d).mkdir(parents=True, exist_ok=True)
        env = {"PATH": os.environ["PATH"], "HOME": str(home), "TMPDIR": str(home / "tmp"),
               "PVPDW_CACHE": str(home / "cache"), "MPLBACKEND": "Agg", "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
        return subprocess.Popen(["ip", "netns", "exec", self.ns(host), *cmd], env=env, cwd=home, **kw)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(30)


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """Four hosts: the scheduler and two workers running, the client idle."""
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.fail("the multi-host cluster test makes network namespaces: it needs root and iproute2 "
                    "(Debian package iproute2)")
    tag = f"pv{os.getpid() % 100000}"
    net = Hosts(tag, f"10.{200 + os.getpid() % 50}.{os.getpid() % 250}")
    root = tmp_path_factory.mktemp("hosts")
    dask = [sys.executable, "-m", "dask"]
    procs: list[subprocess.Popen] = []
    try:
        net.up()
        sched = f"tcp://{net.address('sched')}:8786"
        procs.append(net.popen("sched", [*dask, "scheduler", "--host", net.address("sched"), "--port", "8786",
                                         "--no-dashboard"], root / "sched",
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        _wait_for_line(procs[0], b"Scheduler at")
        workers = []
        for w in ("w0", "w1"):
            workers.append(net.popen(w, [*dask, "worker", sched, "--host", net.address(w), "--nthreads", "1",
                                         "--no-nanny", "--no-dashboard", "--name", w, "--preload", GATE], root / w,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
            _wait_for_line(workers[-1], b"Registered to")
        procs += workers
        yield {"net": net, "root": root, "scheduler": sched, "workers": workers}
    finally:
        for p in reversed(procs):
            _stop(p)
        net.down()


def _wait_for_line(proc: subprocess.Popen, marker: bytes) -> None:
    """Read `proc`'s stderr up to a line holding `marker`, then keep the pipe drained."""
    lines = []
    while True:
        line = proc.stderr.readline()
        if not line:
            raise AssertionError(f"{proc.args[3:7]} ended before '{marker.decode()}':\n"
                                 + b"".join(lines[-20:]).decode(errors="replace"))
        lines.append(line)
        if marker in line:
            break
    threading.Thread(target=proc.stderr.read, daemon=True).start()


def _rows_done(path: Path) -> int:
    """Rows the store at `path` holds complete (0 until it is created)."""
    return int(Store(path, writable=False).verify()[0].sum()) if (path / CREATED).exists() else 0


def _same(a, b) -> list[str]:
    bad = [v for v in a.data_vars if v not in TIMING
           and not np.array_equal(a[v].values, b[v].values, equal_nan=a[v].dtype.kind == "f")]
    return bad + [c for c in a.coords if not np.array_equal(a[c].values, b[c].values)]


def test_the_namespaces_reach_each_other_and_nothing_else(hosts):
    """The client reaches the scheduler; no host has a route out of the subnet."""
    net = hosts["net"]
    probe = ("import socket, sys; s = socket.create_connection((sys.argv[1], 8786), timeout=10); s.close(); "
             "print('ok')")
    r = subprocess.run(["ip", "netns", "exec", net.ns("client"), sys.executable, "-c", probe,
                        net.address("sched")], capture_output=True, text=True, timeout=WAIT)
    assert r.stdout.strip() == "ok", r.stderr
    for host in HOSTS:
        routes = subprocess.run(["ip", "netns", "exec", net.ns(host), "ip", "route"], capture_output=True,
                                text=True, check=True).stdout
        assert "default" not in routes and routes.count("\n") == 1, routes


def test_a_map_on_separate_hosts_survives_a_killed_worker_and_equals_the_serial_map(hosts, tmp_path):
    """The client on its own host maps on the scheduler's two workers; one worker is killed
    (kill -9) once the first row is in the store, while both hold their second row task (the
    gate preload), so the kill is mid-map however the rows and this process are scheduled.
    Released, the map completes on the other worker and is
    the serial map to the bit; no worker host built an FMU or wrote outside its own folder."""
    net, root = hosts["net"], hosts["root"]
    serial = tmp_path / "serial"
    r = subprocess.run([sys.executable, "-m", "pvpdw_cosim.cli", "atlas", *GRID, "--serial", "--quiet",
                        "--out", str(serial)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]

    home = root / "client"
    out = home / "map"
    client = net.popen("client", [sys.executable, "-m", "pvpdw_cosim.cli", "atlas", *GRID,
                                  "--scheduler", hosts["scheduler"], "--quiet", "--out", str(out)],
                       home, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        rows_at_kill = kill_mid_map(lambda: _rows_done(out), lambda: client.poll() is None, hosts["workers"], WAIT)
        stdout, stderr = client.communicate(timeout=WAIT)
    finally:
        _stop(client)
    assert client.returncode == 0, stderr[-2000:]
    n_rows = Store(out, writable=False).verify()[0].size
    assert 1 <= rows_at_kill <= 2 < n_rows, f"the worker was killed after {rows_at_kill} of {n_rows} rows"
    assert "2 workers" in stdout + stderr or "dask scheduler" in stdout + stderr, stdout + stderr
    assert not _same(load(serial), load(out))
    for w in ("w0", "w1"):
        assert not any((root / w / "cache").iterdir()), f"{w} built or cached an FMU of its own"
