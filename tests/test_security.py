"""Safety of what runs: Zenoh settings passed through, no secret logged, no pickle loaded."""

import json
import logging
import pickle
import time
from pathlib import Path

import pytest
import zenoh

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from service.daemon import Daemon
from service.settings import load_settings
from service.zenoh_session import open_session, session_config
from tests.test_service import _free_port

SECRET = "correct-horse-battery-staple"


def _zenoh_file(tmp_path) -> str:
    """A Zenoh configuration as a deployment would give one: an identity, user and password
    authentication, and multicast scouting switched on (which kneestream must switch off)."""
    path = tmp_path / "zenoh.json5"
    body = """{
      // the session's identity, and credentials for a router that asks for them
      id: "a1b2c3d4e5f60718",
      transport: { auth: { usrpwd: { user: "knee", password: "SECRET" } } },
      scouting: { multicast: { enabled: true } },
    }"""
    path.write_text(body.replace("SECRET", SECRET))
    return str(path)


def test_a_zenoh_file_is_passed_through_beneath_kneestreams_settings(tmp_path):
    config = session_config("peer", ["tcp/127.0.0.1:0"], [], _zenoh_file(tmp_path))
    assert json.loads(config.get_json("id")) == "a1b2c3d4e5f60718"
    assert json.loads(config.get_json("transport/auth/usrpwd/user")) == "knee"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]


def test_a_bad_zenoh_file_fails_in_one_line_without_the_build_machines_paths(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="not a Zenoh configuration") as error:
        session_config("peer", [], [], bad)
    assert "\n" not in str(error.value) and ".cargo" not in str(error.value)


def test_the_daemon_never_logs_a_secret_from_its_configuration(tmp_path, caplog):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    settings = load_settings(device="secure", listen=[endpoint], zenoh_config=_zenoh_file(tmp_path))
    with caplog.at_level(logging.DEBUG):
        daemon = Daemon(settings, load_model(default_weights("full")))
        status = json.dumps(daemon.status())
        daemon.close()
    assert caplog.records and all(SECRET not in record.getMessage() for record in caplog.records)
    assert SECRET not in status


class _Payload:
    def __reduce__(self):
        return (print, ("code ran",))


@pytest.mark.parametrize("load", [load_model, load_thigh])
def test_weights_that_would_run_code_are_refused(tmp_path, load):
    path = tmp_path / "evil.pt"
    with path.open("wb") as file:
        pickle.dump({"config": _Payload(), "model": {}}, file, protocol=2)
    with pytest.raises(ValueError, match="weights file") as error:
        load(path)
    assert "\n" not in str(error.value)


ACL_EXAMPLE = Path(__file__).resolve().parents[1] / "docker" / "zenoh-router-acl.json5"


def test_the_example_acl_keeps_calibrate_to_the_controller(tmp_path):
    """The router of docker/zenoh-router-acl.json5, the daemon its client: the controller's
    calibration request reaches the daemon, a viewer's is refused by the router; both read status."""
    users = {"kneestream-daemon": "d-pass", "controller": "c-pass", "viewer": "v-pass"}
    (tmp_path / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router_file = tmp_path / "router.json5"
    example = ACL_EXAMPLE.read_text().replace("tcp/127.0.0.1:7447", endpoint)
    router_file.write_text(example.replace("/etc/kneestream/zenoh-users.txt", str(tmp_path / "users.txt")))
    for user, password in users.items():
        credentials = {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}
        (tmp_path / f"{user}.json5").write_text(json.dumps(credentials))
    router = open_session("router", [endpoint], [], router_file)
    settings = load_settings(device="acl", mode="client", connect=[endpoint],
                             zenoh_config=tmp_path / "kneestream-daemon.json5")  # fmt: skip
    daemon = Daemon(settings, load_model(default_weights("full")))
    answers = {}
    for user in ("controller", "viewer"):
        client = open_session("client", [], [endpoint], tmp_path / f"{user}.json5")
        time.sleep(0.5)
        calibrate = list(client.get("kneestream/acl/calibrate?request=calibrate", timeout=2.0))
        status = list(client.get("kneestream/acl/status", timeout=2.0))
        answers[user] = ([r.ok is not None for r in calibrate], [r.ok is not None for r in status])
        client.close()
    with pytest.raises(zenoh.ZError):  # no password, no session: the router authenticates everyone
        open_session("client", [], [endpoint])
    counters = daemon.status("acl")["counters"]
    daemon.close()
    router.close()
    assert answers == {"controller": ([True], [True]), "viewer": ([], [True])}
    assert counters["calibrations_requested"] == 1
