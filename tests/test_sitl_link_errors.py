"""A link the runner cannot use is an error naming the URL, never silence: a malformed URL
(MAVSDK's ``udpout://HOST:PORT`` included, which the CLI normalises before it reaches the
sim), and a link whose sends fail, which stops the run with the URL and the OS error.
Sockets are on loopback; the failing send is injected (no traffic leaves the host)."""

from __future__ import annotations

import errno
import socket

import pytest
from sitl_util import scenario

from sim.sitl import SitlAutopilot
from sim.sitl.io_loop import Runner
from sim.sitl.link import LinkError, UdpEndpoint, parse_url


@pytest.mark.parametrize(
    "url",
    [
        "udpout://127.0.0.1:14592",
        "udpin://0.0.0.0:14540",
        "udpout:127.0.0.1/x:14550",
        "udpout:-bad-.host:14550",
        "udpout:300.1.2.3:14550",
        "udpout:127.0.0.1:",
    ],
)
def test_unusable_url_is_refused_naming_it(url):
    with pytest.raises(ValueError) as e:
        parse_url(url)
    assert url in str(e.value)


def test_mavsdk_style_url_names_the_pymavlink_form():
    with pytest.raises(ValueError, match=r"udpout:127\.0\.0\.1:14592"):
        parse_url("udpout://127.0.0.1:14592")


@pytest.mark.parametrize(
    "url,expect",
    [
        ("udpout:127.0.0.1:14550", ("udpout", "127.0.0.1", 14550)),
        ("udpin:0.0.0.0:14540", ("udpin", "0.0.0.0", 14540)),
        ("udp:localhost:0", ("udpin", "localhost", 0)),
    ],
)
def test_good_urls_parse(url, expect):
    assert parse_url(url) == expect


class FailingSocket:
    """Wraps a real (loopback) socket; every sendto fails as a real one can (no route)."""

    def __init__(self, sock: socket.socket, err: int) -> None:
        self.sock, self.err, self.sends = sock, err, 0

    def sendto(self, *_a) -> int:
        self.sends += 1
        raise OSError(self.err, "Network is unreachable" if self.err == errno.ENETUNREACH else "busy")

    def __getattr__(self, name):
        return getattr(self.sock, name)


def _runner_with_failing_send(err: int) -> tuple[Runner, FailingSocket, str]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a receiver that never reads
    sink.bind(("127.0.0.1", 0))
    url = f"udpout:127.0.0.1:{sink.getsockname()[1]}"
    ap = SitlAutopilot(scenario(), "px4", seed=0)
    t = [0.0]
    runner = Runner(ap, [url], speed=1.0, duration_s=30.0, clock=lambda: t[0])
    runner._wait = lambda timeout_s: t.__setitem__(0, t[0] + max(timeout_s, 1e-6))
    fs = FailingSocket(runner.endpoints[0].sock, err)
    runner.endpoints[0].sock = fs
    sink.close()
    return runner, fs, url


def test_a_link_whose_sends_fail_stops_the_run_naming_url_and_os_error():
    runner, fs, url = _runner_with_failing_send(errno.ENETUNREACH)
    try:
        with pytest.raises(LinkError) as e:
            runner.run()
    finally:
        runner.close()
    msg = str(e.value)
    assert url in msg and "Network is unreachable" in msg
    assert e.value.url == url and e.value.errno == errno.ENETUNREACH
    assert fs.sends == 1  # the first failed send ends it
    final = e.value.final  # the caller can still write the final truth record
    assert final["type"] == "final" and final["link"]["tx_errors"] == 1
    assert final["t_s"] < 1.0


def test_transient_send_errors_are_counted_until_they_persist():
    runner, fs, url = _runner_with_failing_send(errno.ENOBUFS)
    try:
        with pytest.raises(LinkError) as e:
            runner.run()
    finally:
        runner.close()
    assert url in str(e.value) and e.value.errno == errno.ENOBUFS
    ep = runner.endpoints[0]
    assert fs.sends == ep.MAX_CONSECUTIVE_TX_ERRORS == e.value.final["link"]["tx_errors"]


def test_a_send_that_recovers_resets_the_count():
    ep = UdpEndpoint("udpout:127.0.0.1:9")  # discard port on loopback; nothing listens
    try:
        real = ep.sock
        ep.sock = FailingSocket(real, errno.ENOBUFS)
        for _ in range(ep.MAX_CONSECUTIVE_TX_ERRORS - 1):
            ep.send(b"x")
        ep.sock = real
        ep.send(b"x")  # succeeds
        ep.sock = FailingSocket(real, errno.ENOBUFS)
        ep.send(b"x")
        assert ep.tx_errors == ep.MAX_CONSECUTIVE_TX_ERRORS
    finally:
        ep.sock = real
        ep.close()
