"""``angleshift install-service``: the venv, the systemd unit and the example configuration."""

from __future__ import annotations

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


def render_unit(executable: Path, config: Path, user: str | None) -> str:
    """The unit file with this installation's paths (and a fixed user instead of a dynamic one)."""
    text = UNIT.read_text()
    text = text.replace(f"{DEFAULT_VENV}/bin/angleshift", str(executable))
    text = text.replace(DEFAULT_CONFIG, str(config))
    text = text.replace("file:///opt/angleshift/README.md", f"file://{SOURCE / 'README.md'}")
    if user:
        text = text.replace("DynamicUser=yes", f"User={user}\nGroup={user}")
    return text


def install(prefix: Path, user: str | None, use_current_venv: bool) -> list[str]:
    """Install under ``prefix``; returns the lines to print."""
    prefix = prefix.resolve()
    out = []
    if use_current_venv:
        venv = Path(sys.prefix)
    else:
        venv = prefix / DEFAULT_VENV.lstrip("/")
        if not (venv / "bin" / "python").exists():
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run(
            [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(SOURCE)],
            check=True,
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
    unit = prefix / "etc/systemd/system/angleshift.service"
    unit.parent.mkdir(parents=True, exist_ok=True)
    unit.write_text(render_unit(executable, config, user))
    out.append(f"wrote the unit {unit}")
    out.append("enable and start it with:")
    out.append("  sudo systemctl daemon-reload && sudo systemctl enable angleshift")
    out.append("  sudo systemctl start angleshift")
    return out
