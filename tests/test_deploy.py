"""Deployment on a companion board: the unit, sd_notify and the watchdog, signing, recording."""

from __future__ import annotations

import asyncio
import itertools
import re
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.pipeline import Output
from companion.offline.live import fly_live
from companion.offline.replay import replay
from companion.service.config import CompanionConfig, RecordingConfig, SigningConfig
from companion.service.install import install
from companion.service.sdnotify import Notifier
from tests.mavclient import Client
from tests.test_daemon import ENCOUNTERS, mission_north

SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
needs_systemd = pytest.mark.skipif(
    SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed (apt-get install systemd)"
)
EXPOSURE_PINNED = 1.6
KEY = bytes(range(32))


@pytest.fixture(scope="module")
def installed(tmp_path_factory, cold_jit_cache):
    """One install under a prefix, read by the tests below. Its JIT cache starts as a copy of
    one a cold process built (the cold compile and its cache are the compiled tests' to check):
    the install's warm-up then loads it."""
    tmp_path = tmp_path_factory.mktemp("prefix")
    shutil.copytree(cold_jit_cache, tmp_path / "var/cache/angleshift")
    lines = install(tmp_path, None, use_current_venv=True)
    assert any(
        line.startswith("compiled the guidance kernels") and "0 compiled" in line for line in lines
    ), lines
    # Under a prefix it says how to carry the tree over, not what to run on this machine.
    assert lines[-2].startswith(f"installed under {tmp_path.resolve()}")
    assert not any("sudo systemctl" in line for line in lines)
    return tmp_path / "etc/systemd/system/angleshift.service"


@needs_systemd
def test_installed_unit_passes_systemd_analyze_verify(installed):
    proc = subprocess.run(
        [SYSTEMD_ANALYZE, "verify", str(installed)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "Type=notify" in installed.read_text() and "WatchdogSec=5" in installed.read_text()
    config = installed.parents[2] / "angleshift/angleshift.yaml"
    check = subprocess.run(
        [sys.executable, "-m", "companion.cli", "check-config", str(config)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert check.returncode == 0, check.stderr


@needs_systemd
def test_installed_unit_has_the_pinned_exposure_level(installed):
    proc = subprocess.run(
        [SYSTEMD_ANALYZE, "security", "--offline=yes", str(installed)],
        capture_output=True,
        text=True,
        check=False,
    )
    m = re.search(r"Overall exposure level for angleshift\.service: ([0-9.]+)", proc.stdout)
    assert m, proc.stdout[-500:] + proc.stderr
    assert float(m.group(1)) <= EXPOSURE_PINNED + 1e-9


class FakeSystemd:
    """An AF_UNIX datagram socket standing in for systemd's notify socket."""

    def __init__(self, path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.setblocking(False)
        self.path = str(path)
        self.got: list[tuple[float, str]] = []
        asyncio.get_running_loop().add_reader(self.sock.fileno(), self._read)

    def _read(self):
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                return
            for line in data.decode().splitlines():
                self.got.append((time.monotonic(), line))

    def times(self, what):
        return [t for t, line in self.got if line == what]

    def close(self):
        asyncio.get_running_loop().remove_reader(self.sock.fileno())
        self.sock.close()


async def test_notify_ready_watchdog_cadence_stall_and_stopping(tmp_path):
    systemd = FakeSystemd(tmp_path / "notify")
    notifier = Notifier(systemd.path)
    notifier.watchdog_s = 0.4  # as WATCHDOG_USEC=400000 would: pings every 0.2 s
    stalled = []

    def stall(ap, daemon):
        if not stalled and ap.t_s > 40:

            def broken(t):
                raise RuntimeError("stalled decision loop")

            daemon.pipeline.decide = broken  # the reader goes on, decisions stop
            daemon.pipeline.feed = lambda msg, wall_s=None: Output()
            stalled.append(time.monotonic())

    config = mission_north(ENCOUNTERS["head_on"])
    result = await fly_live(config, speedup=10, duration_s=75, during=stall, notifier=notifier)
    systemd.close()
    lines = [line for _, line in systemd.got]
    assert lines[0] == "READY=1"
    assert any(line.startswith("STATUS=tracking 1, avoiding A00001") for line in lines)
    pings = systemd.times("WATCHDOG=1")
    before = [t for t in pings if t < stalled[0]]
    gaps = [b - a for a, b in itertools.pairwise(before[5:])]
    # Half the watchdog interval; a synthesis (tens of ms) may delay one ping, never by the
    # whole interval.
    assert len(before) > 10 and max(gaps) < 0.4
    assert sum(gaps) / len(gaps) == pytest.approx(0.2, abs=0.06)
    after = [t for t in pings if t > stalled[0] + 2.5]
    assert after == [], "pings went on with the decision loop stalled"
    assert not result.daemon.healthy()
    assert lines[-1] == "STOPPING=1" or "STOPPING=1" in lines


def _signed(cfg: CompanionConfig, key_file, require) -> CompanionConfig:
    return replace(cfg, signing=SigningConfig(str(key_file), require, 0))


async def test_signed_link_between_the_daemon_and_the_mock_flies(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY.hex())
    key_file.chmod(0o600)  # a key open to group or others is refused
    config = mission_north(
        ENCOUNTERS["head_on"], mock={"signing": {"key_hex": KEY.hex(), "require": True}}
    )
    result = await fly_live(
        config, speedup=20, duration_s=60, config=_signed(CompanionConfig(), key_file, True)
    )
    assert result.took_over and result.handed_back
    assert result.mock.received_names["SET_POSITION_TARGET_LOCAL_NED"] > 100
    assert result.daemon.link.parser.signing.goodsig_count > 100
    assert result.daemon.link.rejected_unsigned == 0
    assert all(link.rejected == 0 for link in result.mock.links)  # all we sent was signed


async def test_unsigned_or_wrongly_signed_input_is_refused_when_signing_is_required(tmp_path):
    config = mission_north(
        [ENCOUNTERS["head_on"][0]],
        duration=600,
        mock={"signing": {"key_hex": KEY.hex(), "require": True}},
    )
    from sitl_mock import MockAutopilot

    async with MockAutopilot(config, speedup=10) as ap:
        host, port = ap.address
        rogue = Client(f"udpout:{host}:{port}")  # unsigned
        rogue.send(
            rogue.codec.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 129, 6, 0, 0, 0, 0, 0)
        )
        wrong = Client(f"udpout:{host}:{port}", system=250)
        wrong.codec.signing.secret_key = b"\x01" * 32
        wrong.codec.signing.sign_outgoing = True
        wrong.send(
            wrong.codec.command_long_encode(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        )
        await ap.run_for(2.0)
        assert ap.mode == "MISSION"  # neither command was obeyed
        assert sum(link.rejected for link in ap.links) >= 3  # heartbeats and commands
        assert not ap.commands_seen
        rogue.close()
        wrong.close()


async def test_recording_writes_a_rotating_tlog_that_replays(tmp_path):
    rec_dir = tmp_path / "logs"
    cfg = replace(
        CompanionConfig(),
        recording=RecordingConfig(True, str(rec_dir), max_file_bytes=200_000, max_files=3),
    )
    result = await fly_live(
        mission_north(ENCOUNTERS["head_on"]), speedup=20, duration_s=50, config=cfg
    )
    files = result.daemon.recorder.files()
    assert 1 <= len(files) <= 3
    assert all(f.stat().st_size <= 200_000 + 300 for f in files)
    r = replay(files[-1])
    assert r.messages > 100 and r.vehicle["autopilot"] == "MAV_AUTOPILOT_PX4"


def test_a_bad_config_at_start_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("signing: {require_signed_commands: true}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        check=False,
        timeout=30,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"angleshift run: {bad}: 'signing.require_signed_commands' = true: needs "
        "'signing.key_file' (the key to check)"
    ]
