"""The job pool's size honours cgroup CPU quotas (`docker run --cpus`), not only the affinity mask."""
from __future__ import annotations

import math
import os
from pathlib import Path

from locomotion_service.config import Settings
from locomotion_service.jobs.cpus import cgroup_cpu_limit, usable_cpus


def _tree(tmp_path: Path, proc: str, files: dict[str, str]) -> tuple[Path, Path]:
    root = tmp_path / "cgroup"
    for relative, text in files.items():
        (root / relative).parent.mkdir(parents=True, exist_ok=True)
        (root / relative).write_text(text)
    root.mkdir(exist_ok=True)
    (tmp_path / "self_cgroup").write_text(proc)
    return root, tmp_path / "self_cgroup"


def test_cgroup_v2_quota_in_the_process_cgroup_or_an_ancestor(tmp_path):
    root, proc = _tree(tmp_path, "0::/system.slice/app.service\n",
                       {"system.slice/app.service/cpu.max": "max 100000\n", "system.slice/cpu.max": "150000 100000\n"})
    assert cgroup_cpu_limit(root, proc) == 1.5
    assert usable_cpus(root, proc) == min(len(os.sched_getaffinity(0)), 2)


def test_a_container_sees_its_quota_at_the_cgroup_root(tmp_path):
    root, proc = _tree(tmp_path, "0::/\n", {"cpu.max": "50000 100000\n"})
    assert cgroup_cpu_limit(root, proc) == 0.5
    assert usable_cpus(root, proc) == 1


def test_no_quota_leaves_the_affinity_mask(tmp_path):
    root, proc = _tree(tmp_path, "0::/\n", {"cpu.max": "max 100000\n"})
    assert cgroup_cpu_limit(root, proc) is None
    assert usable_cpus(root, proc) == len(os.sched_getaffinity(0))
    assert cgroup_cpu_limit(tmp_path / "absent", tmp_path / "absent_proc") is None


def test_cgroup_v1_cfs_quota(tmp_path):
    root, proc = _tree(tmp_path, "4:cpu,cpuacct:/docker/abc\n3:memory:/docker/abc\n",
                       {"cpu,cpuacct/docker/abc/cpu.cfs_quota_us": "300000\n",
                        "cpu,cpuacct/docker/abc/cpu.cfs_period_us": "100000\n"})
    assert cgroup_cpu_limit(root, proc) == 3.0
    unlimited, proc2 = _tree(tmp_path / "b", "4:cpu,cpuacct:/\n", {"cpu,cpuacct/cpu.cfs_quota_us": "-1\n",
                                                                    "cpu,cpuacct/cpu.cfs_period_us": "100000\n"})
    assert cgroup_cpu_limit(unlimited, proc2) is None


def test_the_settings_default_is_the_usable_cpus(monkeypatch):
    monkeypatch.delenv("LOCOMOTION_WORKERS", raising=False)
    limit = cgroup_cpu_limit()
    expected = len(os.sched_getaffinity(0)) if limit is None else min(len(os.sched_getaffinity(0)),
                                                                      max(1, math.ceil(limit)))
    assert Settings.from_env().workers == expected


def test_job_processes_get_one_thread_per_numeric_library_unless_the_operator_chose():
    from locomotion_service.jobs.cpus import THREAD_VARIABLES, one_thread_per_process

    environ = {"MKL_NUM_THREADS": "4"}
    assert one_thread_per_process(environ)
    assert environ == {**{name: "1" for name in THREAD_VARIABLES}, "MKL_NUM_THREADS": "4"}
    assert not one_thread_per_process(environ)  # nothing missing: `locomotion worker` does not start again
