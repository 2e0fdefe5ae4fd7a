"""Reliability item 10: ``kill -9`` of the parent of ``--jobs 2`` leaves no worker (nor the
resource tracker) behind."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest

psutil = pytest.importorskip("psutil")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux; the watchdog is tested there too")
@pytest.mark.parametrize("start", ["fork", "forkserver", "spawn"])
def test_workers_die_with_a_killed_parent(tmp_path, start):
    script = (
        "from tralign.datasets import open_dataset, sample_path\n"
        "from tralign.evaluation.runner import evaluate\n"
        # Slow enough per image that the kill lands while the workers are busy.
        f"evaluate([open_dataset(sample_path())] * 1, ['grief-sift', 'kaze'], {str(tmp_path / 'run')!r}, jobs=2)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "TRALIGN_START_METHOD": start})
    children: list = []
    try:
        # Progress, not a CPU share over a time window (which a loaded machine does not give):
        # two worker processes each with some CPU time spent (numpy, OpenCV and tralign
        # imported, the initializer run). The deadline only keeps a broken run from hanging.
        deadline = time.monotonic() + 300
        workers: list = []
        while time.monotonic() < deadline and len(workers) < 2 and parent.poll() is None:
            children = psutil.Process(parent.pid).children(recursive=True)
            workers = [c for c in children if _is_worker(c, parent.pid) and _cpu_seconds(c) >= 0.3]
            time.sleep(0.1)
        assert len(workers) >= 2, f"workers did not start: {[c.cmdline() for c in children]}"
        children = psutil.Process(parent.pid).children(recursive=True)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        _, alive = psutil.wait_procs(children, timeout=10)
        assert not alive, f"still running after the parent was killed: {[(p.pid, p.cmdline()) for p in alive]}"
    finally:
        if parent.poll() is None:
            parent.kill()
        for child in children:  # a failing run must not leave its orphans on the machine
            if child.is_running():
                child.kill()


def _is_worker(process, run_pid: int) -> bool:
    """A pool worker of the run: a Python descendant that is neither the resource tracker nor
    the fork server (a child of the run itself; the workers are the fork server's children)."""
    try:
        cmdline, ppid = process.cmdline(), process.ppid()
    except psutil.Error:  # gone already, e.g. the git call that records the commit
        return False
    command = " ".join(cmdline)
    if not cmdline or not os.path.basename(cmdline[0]).startswith("python") or "resource_tracker" in command:
        return False
    return not ("forkserver" in command and ppid == run_pid)


def _cpu_seconds(process) -> float:
    try:
        times = process.cpu_times()
    except psutil.Error:
        return 0.0
    return times.user + times.system


def test_die_with_parent_exits_when_the_parent_is_gone():
    # The portable fallback alone: a grandchild whose parent exits must exit by itself. The
    # parent hands it its own pid and exits only once the grandchild says it watches that pid
    # (a grandchild that read os.getppid() after a slow import would watch init instead). The
    # time limits are hang guards, never the property tested.
    code = (
        "import os, subprocess, sys\n"
        "child = subprocess.Popen([sys.executable, '-c', "
        "'import sys, time\\nfrom tralign.evaluation.executors import die_with_parent\\n"
        'die_with_parent(int(sys.argv[1]), poll_seconds=0.1, use_prctl=False)\\nprint("armed", flush=True)\\ntime.sleep(300)\', '
        "str(os.getpid())], stdout=subprocess.PIPE, text=True)\n"
        "assert child.stdout.readline().strip() == 'armed'\n"
        "print(child.pid, flush=True)\n"
        "os._exit(0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180, env={**os.environ})
    pid = int(out.stdout.split()[0])
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
            time.sleep(0.1)
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    finally:
        if psutil.pid_exists(pid):  # a failing run must not leave the grandchild behind
            with contextlib.suppress(psutil.Error):
                psutil.Process(pid).kill()
