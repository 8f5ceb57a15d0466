"""Every bad file is one line and exit status 2, never a traceback: the example configuration,
a scenario and a campaign, mutated key by key and byte by byte, through the command line."""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_CONFIG = (ROOT / "systemd/angleshift.yaml").read_text(encoding="utf-8")
CAMPAIGN = (ROOT / "companion/evaluation/campaigns/small-uas.yaml").read_text(encoding="utf-8")
SCENARIO = """\
# Short, so that the mutations that stay valid fly in a fraction of a second.
name: mutated
duration_s: 12
step_s: 0.1
velocity_time_constant_s: 0.3
ownship: {id: own, position_m: [0, 0, -50], velocity_m_s: [10, 0, 0], radius_m: 5}
intruders:
  - id: X1
    position_m: [150, 2, -50]
    velocity_m_s: [-8, 0, 0]
    radius_m: 10
    manoeuvres: [{start_s: 2, duration_s: 2, turn_rate_rad_s: 0.1, climb_rate_m_s: 0.5}]
limits: {max_load_factor_g: 0.5, max_speed_m_s: 15, min_speed_m_s: 0, max_climb_rate_m_s: 3}
avoidance: {separation_margin_m: 5, alert_horizon_s: 20, alert_confirm_s: 0, tie_break: right}
law: {resume: true}
mock: {start: airborne}
"""

HOSTILE = st.sampled_from(
    [
        -1,
        0,
        -0.0,
        10**30,
        2**63,
        1e300,
        -1e300,
        math.nan,
        math.inf,
        -math.inf,
        True,
        False,
        None,
        "",
        "1",
        "fast",
        "x" * 5000,
        "a\x00b",
        "/dev/zero",
        [],
        [1, "a"],
        [[[[1]]]],
        {},
        {"unknown": 1},
    ]
)


def _paths(node: Any, here: tuple = ()) -> list[tuple]:
    """Every key and list index of a parsed document, as paths from the top."""
    out = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else ()
    )
    for key, value in items:
        out.append((*here, key))
        out.extend(_paths(value, (*here, key)))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    for key in path[:-1]:
        doc = doc[key]
    return doc


@st.composite
def document_mutation(draw: st.DrawFn, text: str) -> bytes:
    """The document with one key's value replaced, one key deleted, one unknown key added or one
    section renamed."""
    doc = yaml.safe_load(text)
    path = draw(st.sampled_from(_paths(doc)))
    parent = _parent(doc, path)
    how = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "rename"]))
    if how == "replace":
        parent[path[-1]] = draw(HOSTILE)
    elif how == "delete":
        del parent[path[-1]]
    elif how == "add" and isinstance(parent, dict):
        parent[draw(st.sampled_from(["extra", "url", "radius", "0", "limits"]))] = draw(HOSTILE)
    elif how == "rename" and isinstance(parent, dict):
        parent[str(path[-1]) + draw(st.sampled_from(["_x", "s", "_old"]))] = parent.pop(path[-1])
    return yaml.safe_dump(doc, allow_unicode=False).encode()


@st.composite
def text_mutation(draw: st.DrawFn, text: str) -> bytes:
    """The file's bytes truncated, with bytes inserted, a line duplicated, a section renamed,
    or something very deep or very long appended."""
    raw = text.encode()
    at = draw(st.integers(0, len(raw)))
    how = draw(
        st.sampled_from(["truncate", "insert", "duplicate", "rename", "deep", "long", "bom"])
    )
    if how == "truncate":
        return raw[:at]
    if how == "insert":
        junk = draw(st.sampled_from([b"\x00", b"\xff", b"\xc3(", b"\t", b":", b"- ", b"{", b"&a"]))
        return raw[:at] + junk + raw[at:]
    lines = raw.splitlines(keepends=True)
    k = draw(st.integers(0, len(lines) - 1))
    if how == "duplicate":
        return b"".join([*lines[: k + 1], lines[k], *lines[k + 1 :]])
    if how == "rename":
        return b"".join([*lines[:k], b"z" + lines[k], *lines[k + 1 :]])
    if how == "deep":
        depth = draw(st.sampled_from([40, 2_000, 100_000]))
        return raw + b"deep: " + b"[" * depth + b"]" * depth + b"\n"
    if how == "long":
        return raw + b"long_key: " + b"y" * 500_000 + b"\n"
    return b"\xff\xfe" + text.encode("utf-16-le")


def mutations(text: str) -> st.SearchStrategy[bytes]:
    return st.one_of(document_mutation(text), text_mutation(text))


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def check_one_line(status: int, out: str, err: str, path: Path, ok: tuple[int, ...]) -> None:
    assert "Traceback" not in out + err
    assert status in (*ok, 2), (status, err)
    if status == 2:
        lines = err.splitlines()
        assert len(lines) == 1, err
        assert str(path) in lines[0], lines[0]  # the file, then the key at fault
    else:
        assert err.count("\n") <= 1  # evaluate's timing line


def examples(n: int) -> settings:
    """``n`` examples, however long each takes (a loaded machine is slow, not wrong)."""
    return settings(
        max_examples=n,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@examples(300)
@given(data=mutations(EXAMPLE_CONFIG))
def test_mutated_configurations_pass_or_fail_in_one_line(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "angleshift.yaml"
        path.write_bytes(data)
        status, out, err = run_cli(["check-config", str(path)])
        check_one_line(status, out, err, path, ok=(0,))
        if status == 0:
            assert out.startswith(f"{path}: ok (connection ")


@examples(60)
@given(data=mutations(SCENARIO))
def test_mutated_scenarios_fly_or_fail_in_one_line(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_bytes(data)
        status, out, err = run_cli(["simulate", str(path), "--json"])
        check_one_line(status, out, err, path, ok=(0, 1))  # 1: flown, and the encounter failed


@examples(25)
@given(data=mutations(CAMPAIGN))
def test_mutated_campaigns_run_or_fail_in_one_line(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "campaign.yaml"
        path.write_bytes(data)
        argv = ["evaluate", "--campaign", str(path), "--encounters", "1", "--workers", "1"]
        status, out, err = run_cli(
            [*argv, "--logics", "unequipped,angleshift", "--bootstrap", "10"]
        )
        check_one_line(status, out, err, path, ok=(0,))


@pytest.mark.parametrize(
    ("command", "body"),
    [
        (["check-config"], b"connection: {system_id: " + b"9" * 5000 + b"}\n"),
        (["check-config"], b"signing: {key_file: /dev/zero}\n"),
        (["simulate"], SCENARIO.encode().replace(b"radius_m: 5", b"radius_m: \xff")),
        (["evaluate", "--encounters", "1", "--campaign"], b"encounter: " + b"[" * 50_000),
    ],
)
def test_a_process_given_a_hostile_file_prints_one_line_and_exits_2(tmp_path, command, body):
    path = tmp_path / "hostile.yaml"
    path.write_bytes(body)
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", *command, str(path)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr + proc.stdout
    assert len(proc.stderr.splitlines()) == 1 and str(path) in proc.stderr
