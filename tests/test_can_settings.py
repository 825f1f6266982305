"""Which CAN bus a process opens: the embedded hub with CAN FD by default, else python-can's own
settings (environment, config file) or the `--can-*` options."""

from __future__ import annotations

import argparse
from pathlib import Path

import can
import pytest

from link.can.bus import add_can_arguments, bus_from_args, open_bus, resolve_config
from link.can.contract import encode_actuator
from link.can.decoder import Decoder
from tests.can_support import (
    clean_settings_fixture,  # noqa: F401 (registers the fixtures clean_can_settings, autouse)
    recv_all,
)


def test_default_bus_is_the_embedded_hub_with_can_fd() -> None:
    config = resolve_config()
    assert (config["interface"], config["channel"], config["fd"]) == ("remote", "ws://127.0.0.1:54701/", True)


def test_open_bus_falls_back_to_python_can_environment_variables(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "env-test-channel")
    monkeypatch.setenv("CAN_CONFIG", '{"fd": false}')
    a, b = open_bus(), open_bus()
    try:
        assert a.config["interface"] == "virtual" and a.config["channel"] == "env-test-channel"
        assert a.profile == "classic"
        for msg in encode_actuator(a.profile, 5, 0.1, 1.0, 2.0, 3.0):
            assert a.send(msg)
        decoder = Decoder(b.profile)
        frames = [f for m in recv_all(b, 5) if (f := decoder.feed(m))]
        assert [f.counter for f in frames] == [5]  # type: ignore[union-attr]
    finally:
        a.shutdown()
        b.shutdown()


def test_command_line_flags_and_config_file_select_the_bus(tmp_path: Path) -> None:
    config_file = tmp_path / "can.ini"
    config_file.write_text("[default]\ninterface = virtual\nchannel = file-channel\nbitrate = 500000\n")
    parser = argparse.ArgumentParser()
    add_can_arguments(parser)

    from_file = bus_from_args(parser.parse_args(["--can-config", str(config_file)]))
    overridden = bus_from_args(
        parser.parse_args(["--can-config", str(config_file), "--can-channel", "flag-channel", "--no-can-fd"])
    )
    try:
        assert (from_file.config["channel"], from_file.config["bitrate"], from_file.profile) == (
            "file-channel",
            500000,
            "fd",
        )
        assert (overridden.config["channel"], overridden.profile) == ("flag-channel", "classic")
    finally:
        from_file.shutdown()
        overridden.shutdown()
    hub_args = parser.parse_args(["--can-interface", "remote", "--can-channel", "ws://127.0.0.1:1/", "--can-fd"])
    assert (hub_args.can_interface, hub_args.can_channel, hub_args.can_fd) == ("remote", "ws://127.0.0.1:1/", True)


def test_unknown_interface_fails_at_open_with_python_can_error() -> None:
    with pytest.raises(can.CanInterfaceNotImplementedError, match="nonexistent"):
        open_bus(interface="nonexistent")
