"""The service's configuration: one YAML file, every limit named with its unit.

The file's keys are declared in ``companion.schema.service`` (re-exported here); this module
adds what the file names on this machine, so that ``angleshift check-config`` (the unit's
``ExecStartPre=``) fails on what ``run`` would hit: the signing key file, the directories of
``signing.state_file`` and of the tlogs, and the connection's host. Every problem is one line
(``ConfigError``): the file, the key, its value and what to do.
"""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path
from typing import Any

from companion.schema.errors import problem
from companion.schema.mapping import core_config
from companion.schema.mapping import service_avoider_config as avoider_config
from companion.schema.service import (
    CompanionConfig,
    ConfigError,
    ConnectionConfig,
    LoggingConfig,
    RecordingConfig,
    SafetyConfig,
    ServiceAvoidance,
    SigningConfig,
    TrafficConfig,
    VehicleConfig,
    config_schema,
    parse_config,
    url_problem,
)
from companion.schema.yamlfile import file_label, read_yaml
from companion.service.signing import KeyFileError, load_signing_key

__all__ = [
    "CompanionConfig",
    "ConfigError",
    "ConnectionConfig",
    "LoggingConfig",
    "RecordingConfig",
    "SafetyConfig",
    "ServiceAvoidance",
    "SigningConfig",
    "TrafficConfig",
    "VehicleConfig",
    "avoider_config",
    "check_config",
    "config_from_dict",
    "config_schema",
    "core_config",
    "host_problem",
    "load_config",
    "load_signing_key",
    "recording_directory",
    "url_problem",
]


def recording_directory(cfg: CompanionConfig) -> Path:
    """Where the tlogs are written: ``recording.directory``, else $LOGS_DIRECTORY (systemd's
    ``LogsDirectory=``, its first entry), else ./angleshift-logs."""
    where = cfg.recording.directory or os.environ.get("LOGS_DIRECTORY", "angleshift-logs")
    return Path(where.split(":")[0])


def _cannot_write(directory: Path) -> str | None:
    """Why files cannot be created in ``directory`` (made on the way if missing, as the
    service does), or None. Probes by creating and removing a file (or, for a directory still
    to be made, a directory in its nearest existing parent)."""
    try:
        existing = directory
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            return f"{str(existing)!r} is not a directory"
        if existing == directory:
            fd, probe = tempfile.mkstemp(prefix=".angleshift-probe-", dir=directory)
            os.close(fd)
            os.unlink(probe)
        else:
            os.rmdir(tempfile.mkdtemp(prefix=".angleshift-probe-", dir=existing))
    except OSError as exc:
        return f"cannot write in {str(existing)!r} ({exc.strerror})"
    return None


def _cannot_keep(state: Path) -> str | None:
    """Why the signing timestamp cannot be kept in ``state`` (written to a temporary file
    beside it, then renamed over it), or None."""
    try:
        if state.is_dir():
            return f"{str(state)!r} is a directory: name the file inside it"
        if not state.parent.is_dir():
            return "its directory does not exist"
    except OSError as exc:
        return f"cannot be looked at ({exc.strerror})"
    return _cannot_write(state.parent)


def _check_files(cfg: CompanionConfig, where: str) -> None:
    """The files and directories the configuration names, as the service will use them."""
    s, r = cfg.signing, cfg.recording
    if s.key_file:
        try:
            load_signing_key(s.key_file)  # fail now, naming the key, not at first use
        except KeyFileError as exc:
            raise ConfigError(f"{where}: {str(exc).removeprefix('config: ')}") from None
    if s.state_file and (why := _cannot_keep(Path(s.state_file))):
        raise ConfigError(problem(where, "signing.state_file", s.state_file, why))
    if r.record_tlog and (why := _cannot_write(recording_directory(cfg))):
        fix = "make it writable by the service's user, or set recording.record_tlog: false"
        raise ConfigError(problem(where, "recording.directory", r.directory, f"{why}: {fix}"))


def host_problem(url: str) -> str | None:
    """Why the host of a SCHEME:HOST:PORT connection URL does not resolve, or None (device
    paths are not looked at: a USB adapter may be plugged in later)."""
    if url.startswith("/"):
        return None
    _, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    try:
        socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        return f"host {host!r} does not resolve ({reason})"
    return None


def config_from_dict(data: Any, where: str = "config") -> CompanionConfig:
    """Validate a parsed configuration document (from file ``where``), and the files it
    names; raises ConfigError, one line."""
    cfg = parse_config(data, where)
    _check_files(cfg, where)
    return cfg


def load_config(path: str | Path | None) -> CompanionConfig:
    """Read and validate a configuration file (None: the defaults)."""
    if path is None:
        return CompanionConfig()
    return config_from_dict(read_yaml(path, ConfigError), where=file_label(path))


def check_config(path: str | Path) -> CompanionConfig:
    """What ``angleshift check-config`` checks: :func:`load_config`, and that the connection's
    host resolves."""
    cfg = load_config(path)
    if why := host_problem(cfg.connection.url):
        raise ConfigError(problem(file_label(path), "connection.url", cfg.connection.url, why))
    return cfg
