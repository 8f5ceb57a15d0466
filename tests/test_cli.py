"""The command line as a newcomer meets it: every plausible mistake is one line and exit 2,
Ctrl-C is one line and 130, and nothing ever shows a traceback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _logging_as_it_was():
    """The commands set up the service's logging; give the next test its logging back."""
    import logging

    logger = logging.getLogger("angleshift")
    saved = (list(logger.handlers), logger.propagate, logger.level)
    yield
    logger.handlers[:], logger.propagate, logger.level = saved[0], saved[1], saved[2]


def _busy_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def _mistakes(tmp: Path, busy_port: int) -> dict[str, list[str]]:
    a_file = tmp / "a-file"
    a_file.write_text("x")
    not_yaml = tmp / "bad.yaml"
    not_yaml.write_text("limits: [1, 2\n")
    return {
        "a scenario that is not there": ["simulate", str(tmp / "nosuch.yaml")],
        "a scenario that is not YAML": ["simulate", str(not_yaml)],
        "a tlog that is not there": ["replay", str(tmp / "nosuch.tlog")],
        "a directory as the tlog": ["replay", str(tmp)],
        "a file that is not a tlog": ["replay", str(a_file)],
        "a configuration that is not there": ["check-config", str(tmp / "nosuch.yaml")],
        "a malformed URL": ["run", "--connect", "bogus:url"],
        "a busy port": ["run", "--connect", f"udpin:127.0.0.1:{busy_port}"],
        "a host that does not resolve": ["run", "--connect", "udpout:no-such-host.invalid:14550"],
        "no workers": ["evaluate", "--workers", "0", "--encounters", "1"],
        "an unknown campaign": ["evaluate", "--campaign", "nosuch"],
        "an unknown logic": ["evaluate", "--logics", "angleshift,magic", "--encounters", "1"],
        "a file as the demo's output directory": ["demo", "--out", str(a_file)],
        "a negative speed-up": ["demo", "--speedup", "-1"],
        "an unknown command": ["frobnicate"],
        "an unknown option": ["simulate", "paper-2d", "--colour"],
        "a JSON file that cannot be written": ["simulate", "paper-2d", "--json", "/proc/x.json"],
        "a plot in a format not drawn": ["simulate", "paper-2d", "--plot", str(tmp / "x.txt")],
        "a directory as the plot": ["simulate", "paper-2d", "--plot", str(tmp)],
        "a file as a plot's directory": ["replay", str(a_file), "--plot", f"{a_file}/x.png"],
        "a directory as the CSV": ["replay", str(a_file), "--csv", str(tmp)],
        "a file as the campaign's plot directory": ["evaluate", "--plot", str(a_file)],
        "a stray option after a command": ["replay", str(a_file), "--bogus"],
        "a file as the install prefix": ["install-service", "--prefix", str(a_file)],
        "a user that does not exist": [
            "install-service",
            "--prefix",
            str(tmp / "root"),
            "--user",
            "no-such-user-here",
            "--use-current-venv",
        ],
    }


def test_every_plausible_mistake_is_one_line_and_exit_2(tmp_path, capsys):
    sock, port = _busy_udp_port()
    try:
        for what, argv in _mistakes(tmp_path, port).items():
            with pytest.raises(SystemExit) as exit_info:
                raise SystemExit(main(argv))
            out, err = capsys.readouterr()
            assert exit_info.value.code == 2, (what, out, err)
            lines = [line for line in err.splitlines() if line.strip()]
            assert len(lines) == 1, (what, err)
            assert "Traceback" not in err + out, what
            assert lines[0].startswith("angleshift"), (what, lines[0])
            if argv[0] != "frobnicate":
                assert lines[0].startswith(f"angleshift {argv[0]}"), (what, lines[0])
    finally:
        sock.close()


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith("angleshift ")


def test_json_without_a_file_goes_to_stdout_alone(capsys):
    import json

    assert main(["simulate", "paper-2d", "--json"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out)["scenario"]  # nothing but the JSON on stdout


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _gone(pids: list[int], within_s: float = 20.0) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists()]
        if not alive:
            return True
        time.sleep(0.2)
    return False


def _interrupt(argv: list[str], ready, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run ``angleshift argv``, send SIGINT to it alone once ``ready(proc)`` holds."""
    # The child gets SIGINT as a terminal's foreground job has it. A suite started in the
    # background of a script (``make test &``) has SIGINT ignored, which a child inherits
    # across exec; Python then installs no handler and the Ctrl-C is never seen. A handled
    # signal is reset to its default across exec.
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", *argv],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        signal.signal(signal.SIGINT, before)
    deadline = time.monotonic() + 120
    while not ready(proc) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_ctrl_c_during_the_demo_is_one_line_and_leaves_a_readable_tlog(tmp_path):
    out_dir = tmp_path / "out"

    def flying(proc) -> bool:
        tlog = out_dir / "flight.tlog"
        return tlog.exists() and tlog.stat().st_size > 20_000

    done = _interrupt(["demo", "--out", str(out_dir), "--speedup", "5"], flying, tmp_path)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("angleshift demo: interrupted")
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(out_dir / "flight.tlog"))
    assert log.recv_match(type="HEARTBEAT") is not None


def test_ctrl_c_to_evaluate_alone_stops_it_and_its_workers(tmp_path):
    workers: list[int] = []

    def running(proc) -> bool:
        kids = _children(proc.pid)
        if len(kids) >= 2:
            workers[:] = kids
            return True
        return False

    done = _interrupt(
        ["evaluate", "--encounters", "4000", "--workers", "2", "--bootstrap", "10"],
        running,
        tmp_path,
    )
    assert workers, "the pool never started"
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1] == "angleshift evaluate: interrupted"
    assert _gone(workers), "pool workers outlived the campaign"


def test_killing_evaluate_takes_its_workers_with_it(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "evaluate", "--encounters", "4000"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    kids: list[int] = []
    while len(kids) < 2 and time.monotonic() < deadline:
        kids = _children(proc.pid)
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert kids and _gone(kids), "pool workers orphaned after the parent was killed"


def test_ctrl_c_to_run_with_no_autopilot_says_what_it_waited_for_and_exits_130(tmp_path):
    sock, port = _busy_udp_port()
    sock.close()  # a free port

    def waiting(proc) -> bool:
        return proc.stderr.readline().find("event=waiting") >= 0

    done = _interrupt(["run", "--connect", f"udpin:127.0.0.1:{port}"], waiting, tmp_path)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    assert "event=stopped" in done.stderr
