"""Daemon configuration: defaults stay on this machine; file, environment and flags layer; bad values
fail with one line naming the field."""

import pytest

from service.settings import DEFAULT_LISTEN, load_settings


def test_defaults_are_peer_mode_on_loopback_with_nothing_to_connect():
    settings = load_settings()
    assert settings.mode == "peer" and settings.listen == [DEFAULT_LISTEN] and settings.connect == []


def test_flags_override_environment_override_file(tmp_path, monkeypatch):
    config = tmp_path / "serve.toml"
    config.write_text('device = "from_file"\nsensors = "legs4"\nimu_rate_hz = 200.0\n')
    monkeypatch.setenv("KNEESTREAM_SENSORS", "sparse8")
    settings = load_settings(config, device="from_flag")
    assert (settings.device, settings.sensors, settings.imu_rate_hz) == ("from_flag", "sparse8", 200.0)


@pytest.mark.parametrize(
    ("content", "flags", "message"),
    [
        ('sensors = "paper"\n', {}, "sensors"),
        ("imu_rate_hz = -5\n", {}, "imu_rate_hz"),
        ('listen = ["localhost:7447"]\n', {}, "listen"),
        ('colour = "blue"\n', {}, "colour"),
        ("", {"device": "has spaces"}, "device"),
        ("this is not toml", {}, "serve.toml"),
        ('output_rate = "imu"\nimu_rate_hz = 120\n', {}, "multiple of 50"),
        ('devices = ["a", "*"]\n', {}, "devices"),
        ('devices = ["a", "a"]\n', {}, "devices"),
        ("max_queue_age_s = 0\n", {}, "max_queue_age_s"),
    ],
)
def test_a_bad_value_fails_with_one_line_naming_it(tmp_path, content, flags, message):
    config = tmp_path / "serve.toml"
    config.write_text(content)
    with pytest.raises(ValueError, match=message) as error:
        load_settings(config, **flags)
    assert "\n" not in str(error.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="no such configuration file"):
        load_settings(tmp_path / "absent.toml")
