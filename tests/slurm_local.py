"""A private single-node SLURM cluster on localhost (munged + slurmctld + slurmd).

Used by the tests to submit real SLURM jobs on one machine. Everything lives in one folder:
``slurm.conf``, the munge key and socket, the controller's state, the node's spool and the
daemons' logs. The daemons run in the foreground as children of this process and are stopped by
their pids. Clients (``sbatch``, ``squeue``, ``scontrol``, submitit) find the cluster through the
``SLURM_CONF`` variable in :attr:`LocalSlurmCluster.env`.

Needs root (slurmd starts jobs as their user) and Debian's ``slurm-wlm`` and ``munge``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

from riskmap.utils.atomic import write_text

DAEMONS = ("munged", "slurmctld", "slurmd")


class SlurmClusterError(RuntimeError):
    """The local cluster could not be started; the message holds the daemons' log tails."""


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _node_hardware() -> dict[str, str]:
    """This machine's CPUs/sockets/cores/threads/memory as slurmd sees them (``slurmd -C``)."""
    out = subprocess.run(["slurmd", "-C"], capture_output=True, text=True, check=True).stdout
    fields = dict(item.split("=", 1) for item in out.split() if "=" in item)
    keep = ("CPUs", "Boards", "SocketsPerBoard", "CoresPerSocket", "ThreadsPerCore", "RealMemory")
    return {key: fields[key] for key in keep if key in fields}


class LocalSlurmCluster:
    """A single-node SLURM on localhost in ``root`` (created if missing).

    ``memory_fraction`` of the detected RAM is offered to jobs (MB); ``partition`` is the default
    partition's name. The scheduler runs every second and requeued jobs wait ``cred_expire_s``
    seconds before they start again, so requeue tests finish in seconds instead of minutes.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        partition: str = "debug",
        memory_fraction: float = 0.9,
        cred_expire_s: int = 5,
        kill_wait_s: int = 2,
    ):
        self.root = Path(root).absolute()
        self.partition = partition
        self.memory_fraction = memory_fraction
        self.cred_expire_s = cred_expire_s
        self.kill_wait_s = kill_wait_s
        self.procs: dict[str, subprocess.Popen] = {}
        self.conf = self.root / "slurm.conf"

    @property
    def env(self) -> dict[str, str]:
        """Environment for SLURM clients: a copy of ``os.environ`` with ``SLURM_CONF`` set."""
        return {**os.environ, "SLURM_CONF": str(self.conf)}

    # -- set-up --------------------------------------------------------------------------------
    def _check_tools(self) -> None:
        tools = (*DAEMONS, "sbatch", "sinfo", "scontrol")
        missing = [tool for tool in tools if not shutil.which(tool)]
        if missing:
            raise SlurmClusterError(
                f"missing programs {missing}: install Debian's slurm-wlm and munge "
                "(tools/install_system_deps.sh)"
            )
        if os.geteuid() != 0:
            raise SlurmClusterError("a local SLURM cluster needs root (slurmd runs the jobs)")

    def _write_files(self) -> None:
        for sub in ("state", "spool", "log"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        # munged refuses sockets in folders that others cannot traverse.
        os.chmod(self.root, 0o711)
        key = self.root / "munge.key"
        if not key.exists():
            key.write_bytes(os.urandom(1024))
        os.chmod(key, 0o400)
        hw = _node_hardware()
        memory = int(int(hw.pop("RealMemory", "2048")) * self.memory_fraction)
        node = " ".join(f"{k}={v}" for k, v in hw.items())
        # Without a default, a job that asks for no memory is given the whole node.
        mem_per_cpu = memory // max(1, int(hw.get("CPUs", "1")))
        r = self.root
        lines = [
            "ClusterName=riskmaplocal",
            "SlurmctldHost=localhost",
            f"SlurmctldPort={_free_loopback_port()}",
            f"SlurmdPort={_free_loopback_port()}",
            "SlurmUser=root",
            "SlurmdUser=root",
            "AuthType=auth/munge",
            "CredType=cred/munge",
            f"AuthInfo=socket={r / 'munge.sock'},cred_expire={self.cred_expire_s}",
            f"StateSaveLocation={r / 'state'}",
            f"SlurmdSpoolDir={r / 'spool'}",
            f"SlurmctldPidFile={r / 'slurmctld.pid'}",
            f"SlurmdPidFile={r / 'slurmd.pid'}",
            f"SlurmctldLogFile={r / 'log' / 'slurmctld.log'}",
            f"SlurmdLogFile={r / 'log' / 'slurmd.log'}",
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/none",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core_Memory",
            f"DefMemPerCPU={mem_per_cpu}",
            "SchedulerType=sched/backfill",
            "SchedulerParameters=bf_interval=1,sched_interval=1",
            "MpiDefault=none",
            "SwitchType=switch/none",
            "ReturnToService=2",
            "JobRequeue=1",
            f"KillWait={self.kill_wait_s}",
            "AccountingStorageType=accounting_storage/none",
            "JobAcctGatherType=jobacct_gather/none",
            "JobCompType=jobcomp/none",
            f"NodeName=localhost NodeAddr=127.0.0.1 {node} RealMemory={memory} State=UNKNOWN",
            f"PartitionName={self.partition} Nodes=localhost Default=YES MaxTime=INFINITE State=UP",
        ]
        write_text(self.conf, "\n".join(lines) + "\n")

    def _spawn(self, name: str, argv: list[str]) -> None:
        log = open(self.root / "log" / f"{name}.stdout", "ab")
        self.procs[name] = subprocess.Popen(
            argv, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True
        )
        log.close()

    def start(self, timeout_s: float = 60.0) -> LocalSlurmCluster:
        """Writes the configuration, starts the three daemons and waits for the node to be idle."""
        self._check_tools()
        self._write_files()
        r = self.root
        try:
            self._spawn("munged", [
                "munged", "--foreground", "--force", f"--key-file={r / 'munge.key'}",
                f"--socket={r / 'munge.sock'}", f"--pid-file={r / 'munged.pid'}",
                f"--log-file={r / 'log' / 'munged.log'}", f"--seed-file={r / 'munged.seed'}",
            ])
            self._wait(lambda: (r / "munge.sock").exists(), timeout_s, "munged socket")
            self._spawn("slurmctld", ["slurmctld", "-D", "-f", str(self.conf)])
            self._spawn("slurmd", ["slurmd", "-D", "-f", str(self.conf)])
            self._wait(self._node_idle, timeout_s, "node 'localhost' idle in sinfo")
        except BaseException:
            self.stop()
            raise
        return self

    def _node_idle(self) -> bool:
        res = subprocess.run(
            ["sinfo", "-h", "-N", "-o", "%T"], capture_output=True, text=True, env=self.env
        )
        return res.returncode == 0 and res.stdout.strip() == "idle"

    def _wait(self, ready, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not ready():
            dead = [n for n, p in self.procs.items() if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                reason = f"{dead} exited" if dead else f"timed out after {timeout_s:.0f} s"
                raise SlurmClusterError(f"waiting for {what}: {reason}\n{self.log_tails()}")
            time.sleep(0.2)

    def log_tails(self, lines: int = 15) -> str:
        """The last ``lines`` lines of every daemon log (for error messages)."""
        out = []
        for path in sorted((self.root / "log").glob("*")):
            text = path.read_text(errors="replace").splitlines()[-lines:]
            out.append(f"--- {path.name}\n" + "\n".join(text))
        return "\n".join(out)

    # -- tear-down -----------------------------------------------------------------------------
    def cancel_all_jobs(self, timeout_s: float = 20.0) -> None:
        """Cancels every job of this cluster and waits until the queue is empty."""
        if "slurmctld" not in self.procs or self.procs["slurmctld"].poll() is not None:
            return
        subprocess.run(["scancel", "--full", "--partition", self.partition], env=self.env,
                       capture_output=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            res = subprocess.run(["squeue", "-h", "-o", "%i"], capture_output=True, text=True,
                                 env=self.env)
            if res.returncode != 0 or not res.stdout.strip():
                return
            time.sleep(0.5)

    def stop(self, timeout_s: float = 15.0) -> None:
        """Cancels the remaining jobs, then stops the daemons by their pids (TERM, then KILL)."""
        self.cancel_all_jobs()
        for name in reversed(DAEMONS):
            proc = self.procs.pop(name, None)
            if proc is None or proc.poll() is not None:
                continue
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def __enter__(self) -> LocalSlurmCluster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
