"""Network helpers shared by the tests that start servers (Ray head, roscore)."""

import contextlib
import os
import pathlib
import signal
import socket
import subprocess
import time


def free_ports(n: int) -> list[int]:
    """`n` distinct TCP ports on 127.0.0.1 that nothing listens on right now (the OS picks
    them). All n sockets stay bound until every port is picked, so no two are the same."""
    with contextlib.ExitStack() as stack:
        socks = [stack.enter_context(socket.socket()) for _ in range(n)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]


def start_server(command, ready, *, log_path, env=None, ports=1, tries=3, timeout=60.0):
    """Start the server ``command(*ports)`` on fresh ports (in a session of its own, output
    appended to ``log_path``) until ``ready(*ports)`` holds; (process, ports).

    A start whose process exits before it is ready (a port taken between picking and binding),
    or is not ready within ``timeout`` seconds, is killed and retried on new ports, up to
    ``tries`` times; then AssertionError with the log's tail."""
    for _ in range(tries):
        picked = free_ports(ports)
        with open(log_path, "a") as log:
            proc = subprocess.Popen(command(*picked), env=env, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if ready(*picked):
                return proc, picked
            if proc.poll() is not None:
                break
            time.sleep(0.2)
        stop_server(proc, signal.SIGKILL)
    raise AssertionError(f"`{' '.join(command(*picked))}` did not come up in {tries} tries:\n"
                         + pathlib.Path(log_path).read_text()[-3000:])


def stop_server(proc, sig=signal.SIGTERM, wait=60.0):
    """Send ``sig`` to a server from `start_server` alone (it stops its own children), wait for
    it, then SIGKILL whatever is left in its session's process group."""
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(wait)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


def port_answers(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:port."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0
