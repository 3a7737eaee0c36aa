"""`eagle-tuner` / `eagle-tuner app` as a user runs it: a real subprocess, a real page, Ctrl-C."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import urllib.request

import pytest

pytestmark = pytest.mark.timeout(60)


def _free_endpoint() -> str:
    from eagle_tuner.link import free_loopback_endpoint

    return free_loopback_endpoint()


def test_the_default_command_serves_the_page_on_loopback_and_stops_on_ctrl_c():
    # --connect to a free port nobody listens on: never reach someone else's vehicle on 7447.
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "eagle_tuner",
            "--port",
            "0",
            "--no-sim-vehicle",
            "--connect",
            _free_endpoint(),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        url = None
        for line in p.stdout:
            m = re.search(r"tuning page at (http://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url is not None and url.startswith("http://127.0.0.1:")
        html = urllib.request.urlopen(url, timeout=10).read().decode()
        assert "<html" in html.lower()
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) in (0, 130)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["app", "--port", "99999"], "port"),
        (["app", "--preset", "no-such"], "no-such"),
        (["app", "--connect", "tcp/10.0.0.1:7447"], "loopback"),
        (["app", "--set", "motor.tau=-1"], "motor.tau"),
        (["app", "--zenoh-config", "no/such/tuner.json5"], "zenoh-config"),
        (["app", "--frame-cap", "fast"], "frame cap 'fast'"),
        (["app", "--frame-cap", "0"], "1..240"),
        (["app", "--port", "0", "--drafts", "/"], "--drafts /: a folder; expected a file or 'off'"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args, needle):
    r = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", *args], capture_output=True, text=True, timeout=30
    )
    assert r.returncode == 2, (args, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_drafts_file_named_by_mistake_is_refused_and_left_alone(tmp_path):
    # `--drafts` given a file that is not a drafts file (a preset, a log): refused before the app
    # starts, the file untouched (the app's own unreadable drafts file is moved aside instead).
    wrong = tmp_path / "eagle-2018.toml"
    wrong.write_text("[meta]\nname = 'mine'\n", encoding="utf-8")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "eagle_tuner",
            "app",
            "--port",
            "0",
            "--no-sim-vehicle",
            "--drafts",
            str(wrong),
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "not a drafts file" in r.stderr and "eagle_tuner.drafts/1" in r.stderr, (
        r.stderr
    )
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert wrong.read_text(encoding="utf-8") == "[meta]\nname = 'mine'\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eagle-2018.toml"]
