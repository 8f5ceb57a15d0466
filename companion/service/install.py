"""``angleshift install-service``: the venv, the systemd unit and the example configuration."""

from __future__ import annotations

import os
import pwd
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parents[1]
UNIT = SOURCE / "systemd" / "angleshift.service"
EXAMPLE = SOURCE / "systemd" / "angleshift.yaml"
DEFAULT_VENV = "/opt/angleshift/venv"
DEFAULT_CONFIG = "/etc/angleshift/angleshift.yaml"
HIDDEN_BY_THE_UNIT = {
    "/home": "ProtectHome=",
    "/root": "ProtectHome=",
    "/run/user": "ProtectHome=",
    "/tmp": "PrivateTmp=",
    "/var/tmp": "PrivateTmp=",
}
"""Directories the hardened unit hides from the service: a venv there could not start."""


class InstallError(Exception):
    """The installation cannot be done as asked; the message is one line with the fix."""


def render_unit(executable: Path, config: Path, user: str | None) -> str:
    """The unit file with this installation's paths (and a fixed user instead of a dynamic one)."""
    text = UNIT.read_text()
    text = text.replace(f"{DEFAULT_VENV}/bin/angleshift", str(executable))
    text = text.replace(DEFAULT_CONFIG, str(config))
    text = text.replace("file:///opt/angleshift/README.md", f"file://{SOURCE / 'README.md'}")
    if user:
        text = text.replace("DynamicUser=yes", f"User={user}\nGroup={user}")
    return text


def _hidden(path: Path) -> str | None:
    """The unit setting that hides ``path`` from the service, if one does."""
    for root, setting in HIDDEN_BY_THE_UNIT.items():
        if path == Path(root) or Path(root) in path.parents:
            return setting
    return None


def _warm_cache(venv: Path, cache: Path) -> str:
    """Compile the guidance kernels into the unit's CacheDirectory now, so that the service's
    first start says READY in a fraction of a second instead of compiling for seconds."""
    cache.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [
            str(venv / "bin" / "python"),
            "-c",
            "from guidance.compiled import warm_up; print(warm_up())",
        ],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise InstallError(f"compiling the guidance kernels into {cache} failed: {last}")
    return f"compiled the guidance kernels into {cache} ({done.stdout.strip()})"


def _step(what: str, argv: list[str]) -> None:
    """Run one installation command; its failure is one line naming the step."""
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise InstallError(f"{what} failed (exit {done.returncode}): {last}")


def install(prefix: Path, user: str | None, use_current_venv: bool) -> list[str]:
    """Install under ``prefix``; returns the lines to print."""
    prefix = prefix.resolve()
    out = []
    if user is not None:
        try:
            pwd.getpwnam(user)
        except KeyError:
            raise InstallError(
                f"--user {user!r}: no such user on this machine (create it with "
                f"'sudo useradd --system --groups dialout {user}', or leave --user out for a "
                "dynamic one)"
            ) from None
    if use_current_venv:
        venv = Path(sys.prefix).resolve()
        if prefix == Path("/") and (setting := _hidden(venv)):
            raise InstallError(
                f"--use-current-venv: {venv} is hidden from the service by the unit's "
                f"{setting}; install without --use-current-venv (a venv in {DEFAULT_VENV})"
            )
    else:
        venv = prefix / DEFAULT_VENV.lstrip("/")
        if not (venv / "bin" / "python").exists():
            _step(f"creating the venv {venv}", [sys.executable, "-m", "venv", str(venv)])
        _step(
            f"installing angleshift into {venv}",
            [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(SOURCE)],
        )
        out.append(f"installed angleshift into {venv}")
    executable = venv / "bin" / "angleshift"
    if not executable.exists():
        raise FileNotFoundError(f"{executable}: not found (is angleshift installed in {venv}?)")
    config = prefix / DEFAULT_CONFIG.lstrip("/")
    config.parent.mkdir(parents=True, exist_ok=True)
    if config.exists():
        out.append(f"kept the existing configuration {config}")
    else:
        shutil.copyfile(EXAMPLE, config)
        config.chmod(0o644)
        out.append(f"wrote the example configuration {config} (edit connection.url)")
    cache = prefix / "var/cache/angleshift"
    out.append(_warm_cache(venv, cache))
    unit = prefix / "etc/systemd/system/angleshift.service"
    unit.parent.mkdir(parents=True, exist_ok=True)
    unit.write_text(render_unit(executable, config, user))
    out.append(f"wrote the unit {unit}")
    if prefix != Path("/"):
        # Installed into a tree for an image or another root: this system's systemd is not it.
        out.append(f"installed under {prefix}: copy that tree onto the target's / (or build the")
        out.append("image from it), then on the target: systemctl enable --now angleshift")
        return out
    out.append("enable and start it with:")
    out.append("  sudo systemctl daemon-reload && sudo systemctl enable angleshift")
    out.append("  sudo systemctl start angleshift")
    return out
