"""`--realtime-priority N`: the control loop of `serve` and `robot` runs under SCHED_FIFO.

So do Zenoh's receive and application workers (`rx-*`, `app-*`), at N - 1, and serve's goal
worker (`goals-<robot>`), at N - 2; every other thread keeps the normal policy. `taskctl router
--realtime-priority N` runs its main thread and all of its Zenoh workers at N.

The policy is read back independently from the kernel (os.sched_getscheduler on each thread
of the subprocess), not only from what taskctl reports. Where SCHED_FIFO is not permitted
(no CAP_SYS_NICE and RLIMIT_RTPRIO 0; as root, CAP_SYS_NICE is dropped with setpriv), the
process prints one warning line and runs at normal priority.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _taskctl_net import REPO, ROBOTS, TASKCTL, PlainClient, Procs, free_endpoint, wait_until

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

PRIORITY = 7
FIFO_WARNING = "warning: cannot run the control loop at SCHED_FIFO priority"
ROUTER_FIFO_WARNING = "warning: cannot run the router's Zenoh workers at SCHED_FIFO priority"
ZENOH_WORKERS = ("rx-", "tx-", "acc-", "net-", "app-")
"""The name prefixes of Zenoh's runtime threads (the zenoh-runtime crate names them so)."""


def fifo_permitted() -> bool:
    """Whether a new process may switch itself to SCHED_FIFO here."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def thread_policies(pid: int) -> dict[int, int]:
    """Scheduling policy (SCHED_RESET_ON_FORK masked off) of every thread of `pid`."""
    policies = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            policies[int(task.name)] = os.sched_getscheduler(int(task.name))
        except ProcessLookupError:  # the thread ended meanwhile
            continue
    return {tid: p & ~os.SCHED_RESET_ON_FORK for tid, p in policies.items()}


def threads_named(pid: int, prefix: str) -> set[int]:
    """The ids of the threads of `pid` whose name starts with `prefix`."""
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            if (task / "comm").read_text().startswith(prefix):
                out.add(int(task.name))
        except OSError:  # the thread ended meanwhile
            continue
    return out


CLIENT_WORKERS = ("rx-", "app-")
"""The Zenoh workers serve and robot raise to N - 1: receive and application runtime."""


def receive_threads(pid: int) -> set[int]:
    """The ids of `pid`'s Zenoh workers raised with the loop (threads named rx-*, app-*)."""
    return {t for prefix in CLIENT_WORKERS for t in threads_named(pid, prefix)}


def receive_under_fifo(pid: int) -> bool:
    """Whether `pid` has rx-* and app-* workers, all SCHED_FIFO at PRIORITY - 1 (the kernel's)."""
    receive = receive_threads(pid)
    policies = thread_policies(pid)
    try:
        every_prefix = all(threads_named(pid, prefix) for prefix in CLIENT_WORKERS)
        return every_prefix and all(
            policies.get(tid) == os.SCHED_FIFO
            and os.sched_getparam(tid).sched_priority == PRIORITY - 1
            for tid in receive
        )
    except ProcessLookupError:  # a worker ended meanwhile: look again
        return False


needs_fifo = pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")


@needs_fifo
def test_serve_runs_its_loop_and_zenohs_rx_and_app_workers_under_sched_fifo(procs: Procs) -> None:
    """Serve's loop is SCHED_FIFO at N, rx/app workers N - 1, goal worker N - 2, no other."""
    endpoint = free_endpoint()
    ur5 = str(ROBOTS / "ur5.dh")
    serve = procs.start(
        "serve", ur5, "--listen", endpoint, "--realtime-priority", str(PRIORITY), "--rate", "200"
    )
    robot = procs.start("robot", ur5, "--sim", "--connect", endpoint)
    watcher = PlainClient(endpoint)
    try:
        status = watcher.watch("taskctl/ur5/status")
        assert wait_until(lambda: status.get("tick", 0) > 20, 20), serve.output()
        assert status.get("realtime_priority") == PRIORITY
        p50, p99, worst = (status.get(f"lateness_{k}_us") for k in ("p50", "p99", "max"))
        assert isinstance(p50, float) and isinstance(p99, float) and isinstance(worst, float)
        assert 0.0 <= p50 <= p99 <= worst
        pid = serve.popen.pid
        policies = thread_policies(pid)
        assert policies[pid] == os.SCHED_FIFO
        assert os.sched_getparam(pid).sched_priority == PRIORITY
        assert wait_until(lambda: receive_under_fifo(pid), 10), thread_policies(pid)
        receive = receive_threads(pid)
        policies = thread_policies(pid)
        goals = threads_named(pid, "goals-ur5")  # the goal worker: N - 2, never preempted
        assert len(goals) == 1 and all(policies[tid] == os.SCHED_FIFO for tid in goals)
        assert {os.sched_getparam(tid).sched_priority for tid in goals} == {PRIORITY - 2}
        others = {
            tid: p
            for tid, p in policies.items()
            if tid != pid and tid not in receive and tid not in goals
        }
        assert others and set(others.values()) == {os.SCHED_OTHER}, policies
    finally:
        watcher.close()
    assert f"SCHED_FIFO priority {PRIORITY}" in serve.output()
    assert serve.stop() == 0
    assert robot.stop() == 0


@needs_fifo
def test_robot_runs_its_loop_under_sched_fifo(procs: Procs) -> None:
    """`taskctl robot --realtime-priority N`: its loop thread at N, rx/app workers at N - 1."""
    endpoint = free_endpoint()
    robot = procs.start(
        "robot",
        str(ROBOTS / "ur5.dh"),
        "--sim",
        "--listen",
        endpoint,
        "--realtime-priority",
        str(PRIORITY),
    )
    assert wait_until(lambda: "taskctl robot: ur5" in robot.output(), 20), robot.output()
    pid = robot.popen.pid
    assert f"SCHED_FIFO priority {PRIORITY}" in robot.output()
    assert thread_policies(pid)[pid] == os.SCHED_FIFO
    assert os.sched_getparam(pid).sched_priority == PRIORITY
    watcher = PlainClient(endpoint)  # a connection: the robot's receive workers start
    try:
        assert wait_until(lambda: receive_under_fifo(pid), 10), thread_policies(pid)
    finally:
        watcher.close()
    assert robot.stop() == 0


@needs_fifo
def test_router_runs_all_its_zenoh_workers_under_sched_fifo_and_routes(procs: Procs) -> None:
    """`taskctl router --realtime-priority N`: a put crosses it; main thread and workers at N."""
    endpoint = free_endpoint()
    router = procs.start("router", "--listen", endpoint, "--realtime-priority", str(PRIORITY))
    listener, sender = PlainClient(endpoint), PlainClient(endpoint)  # wait until it listens
    try:
        seen = listener.watch("taskctl/rt/probe")

        def routed() -> bool:
            sender.put("taskctl/rt/probe", {"n": 1})
            return bool(seen.get("n") == 1)

        assert wait_until(routed, 10, poll_s=0.1), router.output()
        pid = router.popen.pid
        line = f"router listening on {endpoint}, SCHED_FIFO priority {PRIORITY}"
        assert wait_until(lambda: line in router.output(), 10), router.output()

        def workers_under_fifo() -> bool:  # raised within the router's refresh, about 1 s
            workers = {t for prefix in ZENOH_WORKERS for t in threads_named(pid, prefix)}
            policies = thread_policies(pid)
            try:
                return bool(workers) and all(
                    policies.get(tid) == os.SCHED_FIFO
                    and os.sched_getparam(tid).sched_priority == PRIORITY
                    for tid in workers
                )
            except ProcessLookupError:  # a worker ended meanwhile: look again
                return False

        assert wait_until(workers_under_fifo, 10), thread_policies(pid)
        assert threads_named(pid, "rx-") and threads_named(pid, "tx-")  # the forwarding path
        assert thread_policies(pid)[pid] == os.SCHED_FIFO
        assert os.sched_getparam(pid).sched_priority == PRIORITY
        seen_before = seen.count
        assert wait_until(lambda: routed() and seen.count > seen_before, 10)  # still routes
    finally:
        listener.close()
        sender.close()
    assert router.stop() == 0


@pytest.mark.parametrize(
    ("args", "started", "warning"),
    [
        (["robot", str(ROBOTS / "ur5.dh"), "--sim"], "taskctl robot: ur5", FIFO_WARNING),
        (["router"], "taskctl router: router listening", ROUTER_FIFO_WARNING),
    ],
    ids=["robot", "router"],
)
def test_not_permitted_warns_once_and_runs_at_normal_priority(
    tmp_path: Path, args: list[str], started: str, warning: str
) -> None:
    """Without CAP_SYS_NICE robot and router print one warning line, no traceback, and run."""
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: cannot drop CAP_SYS_NICE")
        prefix = [setpriv, "--bounding-set", "-sys_nice", "--"]
    log = tmp_path / f"{args[0]}.log"
    args = [*args, "--listen", free_endpoint()]
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [*prefix, *TASKCTL, *args, "--realtime-priority", str(PRIORITY)],
            cwd=REPO,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        try:
            assert wait_until(lambda: started in log.read_text(), 20), log.read_text()
            assert set(thread_policies(proc.pid).values()) == {os.SCHED_OTHER}
        finally:
            proc.send_signal(2)  # SIGINT
            try:
                rc = proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
    text = log.read_text()
    warnings = [line for line in text.splitlines() if warning in line]
    assert len(warnings) == 1, text
    assert warnings[0].startswith(f"taskctl {args[0]}: warning:")
    assert "normal priority" in warnings[0]
    assert "Traceback" not in text
    assert rc == 0, text


@pytest.mark.parametrize("value", ["100", "-1", "x"])
def test_bad_priority_flag_is_one_line_and_exit_2(value: str) -> None:
    """A priority outside 0-99 or not an integer: one error line, exit 2: serve, robot, router."""
    ur5 = str(ROBOTS / "ur5.dh")
    for args in (["serve", ur5], ["robot", ur5, "--sim"], ["router", "--listen", free_endpoint()]):
        out = subprocess.run(
            [*TASKCTL, *args, f"--realtime-priority={value}"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 2, out.stderr
        assert out.stdout == ""
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and "realtime-priority" in lines[0].replace("_", "-"), lines


def test_bad_priority_in_serve_toml_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """realtime_priority = 150 in serve.toml: one error line naming the file and key, exit 2."""
    config = tmp_path / "serve.toml"
    config.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\nrealtime_priority = 150\n')
    out = subprocess.run(
        [*TASKCTL, "serve", "--config", str(config)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert f"{config}: realtime_priority must be an integer from 1 to 99" in lines[0]
