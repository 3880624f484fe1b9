"""The byte link by URL: address handling and real sockets."""

from __future__ import annotations

import socket

import pytest

from amigo_env.errors import ConnectionFailed, ConnectionLost
from backends.aria.transport import Transport, normalize_url


@pytest.mark.parametrize(
    ("given", "url"),
    [
        ("tcp://127.0.0.1", "socket://127.0.0.1:8101"),
        ("tcp://robot.local:9000", "socket://robot.local:9000"),
        ("TCP://10.0.0.5:8101", "socket://10.0.0.5:8101"),
        ("tcp://[::1]:8101", "socket://[::1]:8101"),
        ("socket://localhost:8101", "socket://localhost:8101"),
        ("/dev/ttyUSB0", "/dev/ttyUSB0"),
        ("COM3", "COM3"),
        ("192.168.1.11", "socket://192.168.1.11:8101"),  # the thesis's robot('192.168.1.11')
        ("robot.local:9000", "socket://robot.local:9000"),
        ("loop://", "loop://"),
    ],
)
def test_addresses_map_to_pyserial_urls(given: str, url: str) -> None:
    assert normalize_url(given) == url


@pytest.mark.parametrize("bad", ["", "   ", "tcp://", "tcp://host:99999"])
def test_bad_addresses_are_refused_by_name(bad: str) -> None:
    with pytest.raises(ValueError, match=r"port|host|URL"):
        normalize_url(bad)


def test_nothing_listening_is_a_clear_connect_failure() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(ConnectionFailed, match=f"connect failed.*{port}"):
        Transport(f"tcp://127.0.0.1:{port}")


def test_bytes_both_ways_and_a_closed_peer_over_real_tcp() -> None:
    with socket.create_server(("127.0.0.1", 0)) as listener:
        transport = Transport(f"tcp://127.0.0.1:{listener.getsockname()[1]}")
        peer, _ = listener.accept()
        try:
            assert transport.read(0.05) == b""  # nothing yet: waits, returns empty
            peer.sendall(b"\xfa\xfb\x03\x00\x00\x00")
            assert transport.read(1.0) == b"\xfa\xfb\x03\x00\x00\x00"
            transport.write(b"hello")
            assert peer.recv(16) == b"hello"
            peer.close()
            with pytest.raises(ConnectionLost, match=r"link lost.*disconnected"):
                for _ in range(20):
                    transport.read(0.1)
        finally:
            peer.close()
            transport.close()
            transport.close()  # twice is fine


def test_loop_url_without_a_file_descriptor_polls() -> None:
    transport = Transport("loop://")
    try:
        transport.write(b"abc")
        assert transport.read(0.5) == b"abc"
        assert transport.read(0.02) == b""
    finally:
        transport.close()


def test_a_missing_device_is_a_clear_connect_failure() -> None:
    with pytest.raises(ConnectionFailed, match="/dev/ttyNOPE"):
        Transport("/dev/ttyNOPE")
