"""Structured logs: one line per event, key=value or JSON, to stderr (for journald)."""

from __future__ import annotations

import json
import logging
import sys

_FORMAT = {"value": "kv"}


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", None)
        if _FORMAT["value"] == "json":
            out = {"level": record.levelname.lower(), "logger": record.name}
            if fields is not None:
                out.update(fields)
            else:
                out["message"] = record.getMessage()
            return json.dumps(out, default=str)
        if fields is not None:
            body = " ".join(f"{k}={_kv(v)}" for k, v in fields.items())
        else:
            body = record.getMessage()
        return f"level={record.levelname.lower()} {body}"


def _kv(v) -> str:
    if isinstance(v, float):
        return f"{v:.3f}".rstrip("0").rstrip(".") if abs(v) < 1e6 else f"{v:.6g}"
    s = str(v)
    return f'"{s}"' if (" " in s or not s) else s


def setup_logging(fmt: str = "kv", level: str = "info") -> None:
    """Send the service's logs to stderr, one line per event."""
    _FORMAT["value"] = fmt
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    root = logging.getLogger("angleshift")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False


def log_event(logger: logging.Logger, name: str, level: int = logging.INFO, /, **fields) -> None:
    """Log one event ``name`` with its fields (a field called ``event`` names the cause)."""
    if logger.isEnabledFor(level):
        cause = fields.pop("event", None)
        head = (
            {"event": name} if cause is None or cause == name else {"event": name, "cause": cause}
        )
        logger.log(level, name, extra={"fields": {**head, **fields}})
