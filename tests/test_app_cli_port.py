"""`eagle-tuner app --port P` with P taken: refused (exit 2), never moved quietly to P + 1."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(90)


def test_a_busy_port_is_refused_not_silently_moved():
    from eagle_tuner.link import free_loopback_endpoint

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "eagle_tuner",
                "app",
                "--port",
                str(port),
                "--no-sim-vehicle",
                "--connect",
                free_loopback_endpoint(),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            out, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:  # it served on another port: the bug
                p.kill()
                p.wait()
    assert p.returncode == 2, (out, err)
    assert f"--port {port}: already in use" in err and err.count("\n") == 1
    assert "tuning page at" not in out
