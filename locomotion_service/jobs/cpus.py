"""How many CPUs the process may use: the affinity mask, capped by a cgroup CPU quota.

`docker run --cpus 2` (or a Kubernetes CPU limit) sets a CFS quota, not an affinity mask, so
`os.sched_getaffinity` still sees every core of the host; the quota is read from
cgroup v2 `cpu.max` ("<quota> <period>" or "max <period>") or cgroup v1
`cpu.cfs_quota_us` / `cpu.cfs_period_us` (-1: no quota), in the process's own cgroup.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

CGROUP_ROOT = Path("/sys/fs/cgroup")
PROC_CGROUP = Path("/proc/self/cgroup")


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def _own_cgroups(proc_cgroup: Path) -> dict[str, str]:
    """Controller -> cgroup path of this process ("" is the cgroup v2 unified hierarchy)."""
    out: dict[str, str] = {}
    for line in (_read(proc_cgroup) or "").splitlines():
        parts = line.split(":", 2)
        if len(parts) == 3:
            for controller in parts[1].split(","):
                out[controller] = parts[2]
    return out


def _candidates(root: Path, relative: str) -> list[Path]:
    """The process's cgroup folder and its ancestors (a limit can sit on any of them), deepest first;
    inside a container the cgroup namespace often shows "/", so the root itself is tried too."""
    folder = root / relative.lstrip("/")
    out = [folder, *folder.parents]
    return [p for p in out if p == root or root in p.parents]


def cgroup_cpu_limit(root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> float | None:
    """The CPU quota in CPUs (e.g. 1.5), or None when there is none."""
    cgroups = _own_cgroups(proc_cgroup)
    limits: list[float] = []
    if "" in cgroups:
        for folder in _candidates(root, cgroups[""]):
            text = _read(folder / "cpu.max")
            if text:
                quota, _, period = text.partition(" ")
                if quota != "max" and period and float(period) > 0:
                    limits.append(float(quota) / float(period))
    if "cpu" in cgroups:
        for base in (root / "cpu", root / "cpu,cpuacct", root / "cpuacct,cpu"):
            for folder in _candidates(base, cgroups["cpu"]) if base.is_dir() else []:
                quota, period = _read(folder / "cpu.cfs_quota_us"), _read(folder / "cpu.cfs_period_us")
                if quota and period and int(quota) > 0 and int(period) > 0:
                    limits.append(int(quota) / int(period))
    return min(limits) if limits else None


def usable_cpus(root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> int:
    """Whole CPUs this process may keep busy: min(affinity, ceil(cgroup quota)), at least 1."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    limit = cgroup_cpu_limit(root, proc_cgroup)
    if limit is not None:
        cores = min(cores, max(1, math.ceil(limit)))
    return max(1, cores)


# Each job (and upload) process runs one job on one core; numpy's BLAS (OpenBLAS here), OpenMP or MKL
# would otherwise start a thread pool per process sized to every core, and on a machine whose cores
# the processes already share those threads only contend (and spin) with the other processes' jobs.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def one_thread_per_process(environ=None) -> bool:
    """Set the thread-pool variables of the numeric libraries to 1 where they are not set (a value the
    operator chose is kept); True when one was missing. They are read when numpy is first imported, so
    they reach the processes started (spawned, or exec'd) after this."""
    environ = os.environ if environ is None else environ
    missing = [name for name in THREAD_VARIABLES if name not in environ]
    for name in missing:
        environ[name] = "1"
    return bool(missing)
