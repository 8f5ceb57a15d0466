"""The file schemas: one declaration per key, one set of avoidance defaults, the documents and
the example written from them, and the checks of what a configuration names on the machine."""

from __future__ import annotations

import os
import socket
from dataclasses import fields, replace
from pathlib import Path

import pytest
import yaml

from companion.cli import main
from companion.core.settings import AvoiderConfig
from companion.core.world import WorldSettings
from companion.schema import reference
from companion.schema.campaign import CampaignError, parse_campaign
from companion.schema.mapping import avoidance_settings, core_config
from companion.schema.scenario import ScenarioError, parse_scenario
from companion.schema.sections import AvoidanceSection
from companion.schema.service import SERVICE_LIMITS, config_schema
from companion.schema.yamlfile import MAX_FILE_BYTES, read_yaml
from companion.service.config import CompanionConfig, ConfigError, check_config, load_config
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "systemd/angleshift.yaml"
MINIMAL_SCENARIO = {
    "duration_s": 10,
    "ownship": {"position_m": [0, 0], "velocity_m_s": [5, 0]},
    "intruders": [{"position_m": [100, 0], "velocity_m_s": [-5, 0]}],
}


# ----- one declaration, one set of defaults ---------------------------------------------------


def test_the_avoidance_section_has_one_set_of_defaults_for_every_file():
    service = core_config(CompanionConfig()).avoider
    scenario = parse_scenario(MINIMAL_SCENARIO).avoidance
    campaign = parse_campaign({}).avoidance
    assert avoidance_settings(campaign) == scenario == AvoidanceSettings()
    # The one difference: the service reads real ADS-B, which states no accuracy, so it
    # assumes NACp 10's and NACv 3's; a scenario's traffic is exact, and a campaign's
    # receiver assumes its sensor's errors (perfect here).
    assert avoidance_settings(_exact(CompanionConfig().avoidance)) == scenario
    own = CompanionConfig().avoidance
    assert (own.track_position_sigma_m, own.track_velocity_sigma_m_s) == (4.1, 0.4)
    assert scenario.tracks.exact
    assert (service.separation_margin_m, service.alert_confirm_s, service.alert_horizon_s) == (
        10.0,
        0.5,
        30.0,
    )
    core = AvoiderConfig()
    for f in fields(AvoidanceSettings):
        if f.name != "synthesis":
            assert getattr(scenario, f.name) == getattr(core, f.name), f.name
    assert AvoidanceSection().intruder_radius_m == WorldSettings().intruder_radius_m == 10.0


def test_the_limits_section_starts_from_the_file_kinds_defaults():
    assert CompanionConfig().limits == SERVICE_LIMITS
    assert load_config(None).limits.max_load_factor_g == 0.5
    partial = {"limits": {"max_speed_m_s": 10}}
    from companion.service.config import config_from_dict

    assert config_from_dict(partial).limits == VehicleLimits(0.5, 10.0, 0.0, 3.0, 2.0, 3.0)
    assert parse_scenario({**MINIMAL_SCENARIO, **partial}).limits == VehicleLimits(
        max_speed_m_s=10.0
    )


def test_the_core_gets_every_key_of_the_service_configuration():
    cfg = load_config(EXAMPLE)
    core = core_config(cfg)
    assert core.avoider.limits == cfg.limits and core.session.limits == cfg.limits
    assert core.avoider.excluded_modes == cfg.safety.excluded_modes
    assert len(core.avoider.excluded_modes) == 8
    assert core.avoider.state_timeout_s == 0.5 and core.avoider.tie_side == 1
    assert core.world.intruder_radius_m == 10.0 and core.world.max_tracks == 100
    assert core.session.setpoint_rate_hz == 20.0 and core.ingest.max_track_speed_m_s == 350.0
    assert core.vehicle.frame == "multirotor"


# ----- the example and the documents ----------------------------------------------------------


def _schema_keys() -> set[str]:
    schema = config_schema()
    out = set()
    for section, ref in schema["properties"].items():
        node = schema["$defs"][ref["$ref"].rsplit("/", 1)[-1]]
        out |= {f"{section}.{key}" for key in node["properties"]}
    return out


def test_the_example_configuration_is_valid_and_writes_every_key_with_its_default():
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    written = {f"{section}.{key}" for section, body in data.items() for key in body}
    assert written == _schema_keys()
    assert load_config(EXAMPLE) == CompanionConfig()


@pytest.mark.parametrize(
    ("document", "kind"),
    [
        ("docs/configuration.md", "service"),
        ("docs/scenarios.md", "scenario"),
        ("docs/evaluation.md", "campaign"),
    ],
)
def test_the_documents_list_every_key_with_its_current_default_and_range(document, kind):
    text = (ROOT / document).read_text(encoding="utf-8")
    assert f"<!-- keys: {kind} -->" in text
    assert reference.rewrite(text) == text, f"run python -m companion.schema.reference {document}"
    if kind == "service":
        for key in _schema_keys():
            assert f"| `{key.split('.')[1]}` |" in text, key
        assert "| `heartbeat_rate_hz` | Hz | `1.0` | a number from 0.1 to 10 |" in text
        assert "| `max_load_factor_g` | g | `0.5` | a number from 0.05 to 10 |" in text


# ----- reading the file -----------------------------------------------------------------------


def refused(path) -> str:
    with pytest.raises(ConfigError) as info:
        read_yaml(path, ConfigError)
    return str(info.value)


def test_a_file_that_cannot_be_a_configuration_is_named_with_the_reason(tmp_path):
    assert refused(tmp_path / "nope.yaml") == f"{tmp_path / 'nope.yaml'}: no such file"
    assert refused(tmp_path) == f"{tmp_path}: is a directory, not a regular file"
    assert refused("/dev/zero") == "/dev/zero: is a character device, not a regular file"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert refused(fifo) == f"{fifo}: is a FIFO, not a regular file"
    assert refused("a\x00b.yaml") == "'a\\x00b.yaml': not a usable file name (it holds a NUL byte)"
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    assert refused(big) == f"{big}: larger than 1048576 bytes: not a file of this kind"


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ("x: 1\n".encode("utf-16"), "is UTF-16 text: save it as UTF-8"),
        (b"a: 1\nb: caf\xe9\n", "not UTF-8 text (byte 0xe9 at line 2): save it as UTF-8"),
        (b"a: 1\nb: \x00\n", "line 2: character U+0000 is not allowed in YAML: remove it"),
        (
            b"a: [1\n",
            "not valid YAML at line 2, column 1: expected ',' or ']', but got '<stream end>'",
        ),
        (b"a: 1\nb: 2\na: 3\n", "line 3, column 1: key 'a' given twice (first at line 1)"),
        (b"a: " + b"[" * 40 + b"]" * 40, "line 1, column 35: nested deeper than 32 levels"),
        (b"a: " + b"[" * 100_000, "line 1, column 35: nested deeper than 32 levels"),
        (
            b"a: " + b"9" * 5000,
            "line 1, column 4: an integer of 5000 digits is larger than any key takes",
        ),
    ],
)
def test_malformed_text_is_one_line_with_the_line(tmp_path, body, reason):
    path = tmp_path / "bad.yaml"
    path.write_bytes(body)
    assert refused(path) == f"{path}: {reason}"


def test_a_merge_key_is_not_a_duplicate(tmp_path):
    path = tmp_path / "merge.yaml"
    path.write_text("base: &b {x: 1}\nother:\n  <<: *b\n  x: 2\n")
    assert read_yaml(path, ConfigError) == {"base": {"x": 1}, "other": {"x": 2}}


# ----- what check-config checks on the machine ------------------------------------------------


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "angleshift.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def check(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        check_config(path)
    return str(info.value)


def test_check_config_refuses_a_key_file_others_can_read(tmp_path):
    key = tmp_path / "signing.key"
    key.write_text("correct horse")
    key.chmod(0o644)
    path = write(tmp_path, f"signing: {{key_file: {key}}}\n")
    assert check(path) == (
        f"{path}: 'signing.key_file' = '{key}': is readable or writable by group or others "
        f"(mode 0644): chmod 600 {key}"
    )
    key.chmod(0o600)
    assert check_config(path).signing.key_file == str(key)


def test_check_config_refuses_a_recording_directory_it_cannot_write(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    path = write(tmp_path, f"recording: {{record_tlog: true, directory: {blocker}/logs}}\n")
    assert check(path) == (
        f"{path}: 'recording.directory' = '{blocker}/logs': '{blocker}' is not a directory: "
        "make it writable by the service's user, or set recording.record_tlog: false"
    )
    fine = write(tmp_path, f"recording: {{record_tlog: true, directory: {tmp_path}/new/logs}}\n")
    assert check_config(fine).recording.record_tlog
    assert not (tmp_path / "new").exists()  # probed, not made
    assert sorted(p.name for p in tmp_path.iterdir()) == ["angleshift.yaml", "not-a-dir"]


def test_check_config_refuses_a_state_file_it_cannot_keep(tmp_path):
    path = write(tmp_path, f"signing: {{state_file: {tmp_path}/no/ts}}\n")
    assert check(path) == (
        f"{path}: 'signing.state_file' = '{tmp_path}/no/ts': its directory does not exist"
    )
    path = write(tmp_path, f"signing: {{state_file: {tmp_path}}}\n")
    assert check(path) == (
        f"{path}: 'signing.state_file' = '{tmp_path}': '{tmp_path}' is a directory: name the "
        "file inside it"
    )


def test_check_config_refuses_a_host_that_does_not_resolve(tmp_path, monkeypatch):
    def unknown(host, *args, **kwargs):
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", unknown)
    path = write(tmp_path, "connection: {url: 'udpout:gcs.example:14550'}\n")
    assert check(path) == (
        f"{path}: 'connection.url' = 'udpout:gcs.example:14550': host 'gcs.example' does not "
        "resolve (Name or service not known)"
    )
    assert load_config(path).connection.url == "udpout:gcs.example:14550"  # run: the link retries


def test_check_config_on_the_command_line_is_one_line_and_status_2(tmp_path, capsys):
    path = write(tmp_path, "connection: {heartbeat_rate_hz: 1.0e+300}\n")
    assert main(["check-config", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.err == (
        f"angleshift check-config: {path}: 'connection.heartbeat_rate_hz' = 1e+300: must be a "
        "number from 0.1 to 10 (Hz)\n"
    )
    assert main(["check-config", str(EXAMPLE)]) == 0
    assert capsys.readouterr().out == (
        f"{EXAMPLE}: ok (connection udpin:127.0.0.1:14540, multirotor, load factor limit 0.5 g)\n"
    )


# ----- scenario and campaign documents ---------------------------------------------------------


def test_a_scenario_without_an_avoidance_section_avoids_as_the_service_does():
    sc = parse_scenario(MINIMAL_SCENARIO, default_name="minimal")
    assert sc.name == "minimal" and sc.intruders[0].id == "intruder1"
    assert sc.ownship.position_m.tolist() == [0.0, 0.0, 0.0] and sc.ownship.radius_m == 5.0
    assert sc.avoidance == avoidance_settings(_exact(CompanionConfig().avoidance))


def _exact(avoidance):
    """The service's ``avoidance:`` with its tracks taken as exact, as a scenario's are."""
    return replace(avoidance, track_position_sigma_m=0.0, track_velocity_sigma_m_s=0.0)


def test_a_campaign_range_given_as_one_number_is_named_as_written():
    with pytest.raises(CampaignError) as info:
        parse_campaign({"encounter": {"intruders": 0}})
    assert str(info.value) == (
        "campaign: 'encounter.intruders' = 0: must be a count or [min, max], each a whole number "
        "from 1 to 32"
    )
    with pytest.raises(CampaignError) as info:
        parse_campaign({"avoidance": {"intruder_radius_m": 3}})
    assert str(info.value) == (
        "campaign: 'avoidance.intruder_radius_m' = 3: is for the service's tracks: in a campaign "
        "it is encounter.intruder_radius_m"
    )
    assert parse_campaign({"encounter": {"ownship_speed_m_s": 7}}).encounter.ownship_speed_m_s == (
        7.0,
        7.0,
    )


def test_an_empty_scenario_file_is_named(tmp_path):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(None, "s.yaml")
    assert str(info.value).startswith("s.yaml: must be a mapping (keys: duration_s, ownship, ")


def test_a_path_the_system_cannot_take_is_one_line(tmp_path):
    long = tmp_path / ("x" * 300) / "ts"
    path = write(tmp_path, f"signing: {{state_file: {long}}}\n")
    message = check(path)
    assert message.startswith(f"{path}: 'signing.state_file' = '{tmp_path}/xxxx")
    assert message.endswith("xxxx/ts': cannot be looked at (File name too long)")
    assert "..." in message and len(message) < 400  # the value cut short


def test_flown_live_the_scenarios_avoidance_keys_replace_the_configurations():
    from dataclasses import replace

    from companion.offline.live import daemon_config_for
    from sitl_mock import mock_config_from_dict

    mock = mock_config_from_dict(
        {**MINIMAL_SCENARIO, "avoidance": {"alert_confirm_s": 0, "separation_margin_m": 7}}, "px4"
    )
    base = CompanionConfig()
    base = replace(base, avoidance=replace(base.avoidance, clear_hysteresis_s=4.0))
    av = daemon_config_for(mock, base).avoidance
    assert (av.alert_confirm_s, av.separation_margin_m) == (0.0, 7.0)  # the file's
    assert (av.clear_hysteresis_s, av.alert_horizon_s) == (4.0, 30.0)  # the configuration's
    assert av.intruder_radius_m == 5.0  # the intruder's own (its default radius)
    with pytest.raises(ScenarioError) as info:
        daemon_config_for(mock_config_from_dict({**MINIMAL_SCENARIO, "avoidance": [1]}, "px4"))
    assert str(info.value).startswith("scenario: 'avoidance' = [1]: must be a mapping (keys: ")
