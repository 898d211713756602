"""companion.connect_url: a --connect URL is checked before anything opens, and explained."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.connect_url import (
    LISTENING_KINDS,
    PORT_MAX,
    SENDING_KINDS,
    ConnectUrlError,
    check_connect_url,
    waiting_text,
)


@given(st.sampled_from(LISTENING_KINDS + SENDING_KINDS), st.integers(1, PORT_MAX))
def test_a_network_url_with_a_usable_port_comes_back_unchanged(kind, port):
    url = f"{kind}:127.0.0.1:{port}"
    assert check_connect_url(url) == url


def test_a_serial_device_is_left_to_the_open():
    assert check_connect_url("/dev/ttyACM0") == "/dev/ttyACM0"
    assert check_connect_url("/dev/ttyUSB0,921600") == "/dev/ttyUSB0,921600"


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("udp://127.0.0.1:14540", "expected udpin:HOST:PORT"),
        ("http://127.0.0.1:14540", "expected udpin:HOST:PORT"),
        ("udpin:14540", "expected udpin:HOST:PORT"),
        ("udpout::14540", "expected udpout:HOST:PORT"),
        ("udpin:0.0.0.0:fourteen", "port 'fourteen' is not a number"),
        ("udpin:0.0.0.0:65536", "port 65536 is outside 0..65535"),
        ("udpout:127.0.0.1:0", "port 0 is outside 1..65535"),
        ("tcp:127.0.0.1:-1", "port -1 is outside 1..65535"),
    ],
)
def test_a_bad_url_is_one_clear_error_quoting_it(url, message):
    with pytest.raises(ConnectUrlError, match=message) as info:
        check_connect_url(url)
    assert repr(url) in str(info.value) and "\n" not in str(info.value)


def test_a_listening_port_may_be_zero_the_system_picks_one():
    assert check_connect_url("udpin:0.0.0.0:0") == "udpin:0.0.0.0:0"


def test_the_waiting_text_says_which_side_sends_first():
    listening = waiting_text("udpin:0.0.0.0:14540", 30.0)
    assert "on 0.0.0.0:14540" in listening and "the vehicle must send first" in listening
    assert "sitl serve --mavlink udpout:127.0.0.1:14540" in listening
    sending = waiting_text("udpout:10.0.0.2:14580", 5.0)
    assert "from 10.0.0.2:14580" in sending and "the vehicle must listen" in sending
    assert "up to 5 s" in sending
    assert "serial device /dev/ttyACM0" in waiting_text("/dev/ttyACM0", 1.0)
