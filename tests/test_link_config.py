"""link/config.py: the network rule is built in, and "connected" means a peer is really there."""

import json

import pytest
from link_helpers import free_loopback_endpoint, raw_session

from eagle_tuner.link.config import (
    LinkConfig,
    LinkConfigError,
    build_config,
    check_endpoint,
    is_connected,
    open_session,
    wait_connected,
)


def _get(cfg, key):
    return json.loads(cfg.get_json(key))


def test_defaults_never_scout_and_never_listen_on_all_interfaces():
    cfg = build_config(LinkConfig())
    assert _get(cfg, "mode") == "peer"
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert _get(cfg, "scouting/gossip/enabled") is False
    # Zenoh's own default would be tcp/[::]:0 (every interface): we listen nowhere unless told.
    assert _get(cfg, "listen/endpoints") == []
    assert _get(cfg, "connect/endpoints") == []
    assert _get(cfg, "transport/link/tx/lease") == 1000


def test_endpoints_and_mode_reach_the_zenoh_config():
    ep = "tcp/127.0.0.1:7999"
    cfg = build_config(LinkConfig(mode="client", connect=(ep,), prefix="lab/eagle"))
    assert _get(cfg, "mode") == "client"
    assert _get(cfg, "connect/endpoints") == [ep]


@pytest.mark.parametrize(
    "bad", ["tcp/10.0.0.5:7447", "tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/example.org:1"]
)
def test_non_loopback_endpoints_are_refused_unless_allowed(bad):
    with pytest.raises(LinkConfigError) as e:
        LinkConfig(listen=(bad,))
    assert e.value.field == "listen" and e.value.value == bad and "loopback" in e.value.expected
    assert LinkConfig(connect=(bad,), allow_remote=True).connect == (bad,)


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp/127.0.0.1", "carrier-pigeon/127.0.0.1:1", "", 7447])
def test_malformed_endpoints_name_the_field(bad):
    with pytest.raises(LinkConfigError) as e:
        check_endpoint(bad, field="connect")
    assert e.value.field == "connect"


@pytest.mark.parametrize(
    "field,value",
    [
        ("prefix", "a b"),
        ("prefix", ""),
        ("mode", "broker"),
        ("lease_ms", 5),
        ("keep_alive", 0),
        ("retry_ms", 10**9),
    ],
)
def test_bad_options(field, value):
    with pytest.raises(LinkConfigError) as e:
        LinkConfig(**{field: value})
    assert e.value.field == field


def test_client_mode_needs_a_router():
    with pytest.raises(LinkConfigError, match="router"):
        LinkConfig(mode="client")


def test_user_file_is_the_base_and_its_endpoints_are_checked(tmp_path):
    good = tmp_path / "good.json5"
    good.write_text('{ mode: "peer", // a comment, json5\n connect: { endpoints: ["tcp/127.0.0.1:7001"] } }')
    cfg = build_config(LinkConfig(config_file=str(good)))
    assert _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7001"]
    assert _get(cfg, "scouting/multicast/enabled") is False  # forced even if the file said otherwise
    remote = tmp_path / "remote.json5"
    remote.write_text('{ connect: { endpoints: ["tcp/192.168.1.10:7447"] } }')
    with pytest.raises(LinkConfigError, match="loopback"):
        build_config(LinkConfig(config_file=str(remote)))
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(LinkConfigError) as e:
        build_config(LinkConfig(config_file=str(broken)))
    assert e.value.field == "config_file"
    with pytest.raises(LinkConfigError):
        build_config(LinkConfig(config_file=str(tmp_path / "missing.json5")))


def test_connected_only_when_a_peer_is_really_there():
    ep = free_loopback_endpoint()
    lonely = open_session(LinkConfig(connect=(ep,), retry_ms=100))
    try:
        assert not is_connected(lonely)
        assert not wait_connected(lonely, 0.3)
        with raw_session(listen=(ep,)):
            assert wait_connected(lonely, 5.0)
        # the listener is gone: the session notices (socket closed) and no longer claims a link
        assert _eventually(lambda: not is_connected(lonely), 3.0)
    finally:
        lonely.close()


def test_a_taken_listen_port_is_a_clear_error():
    ep = free_loopback_endpoint()
    with raw_session(listen=(ep,)):
        with pytest.raises(LinkConfigError) as e:
            open_session(LinkConfig(listen=(ep,)))
    assert e.value.field == "listen"


def _eventually(pred, timeout):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def test_every_session_caps_the_message_size_zenoh_reassembles(tmp_path):
    from eagle_tuner.link.config import MAX_MESSAGE_BYTES

    key = "transport/link/rx/max_message_size"
    assert _get(build_config(LinkConfig()), key) == MAX_MESSAGE_BYTES  # Zenoh's default is 1 GiB
    big = tmp_path / "big.json5"
    big.write_text("{transport: {link: {rx: {max_message_size: 1073741824}}}}")
    assert _get(build_config(LinkConfig(config_file=str(big))), key) == MAX_MESSAGE_BYTES
    small = tmp_path / "small.json5"
    small.write_text("{transport: {link: {rx: {max_message_size: 300000}}}}")
    assert _get(build_config(LinkConfig(config_file=str(small))), key) == 300000
