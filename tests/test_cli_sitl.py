"""``plume-pilot sitl`` on the command line (the SITL's own, ``python -m sim.sitl``):
connection strings go through the same parser as ``plume-pilot fly``
(plume_common.connection.normalize_url); the SITL's command line runs without the pilot."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from plume_pilot.cli import main


def _sitl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "plume_pilot.cli", "sitl", "--speed", "50", "--duration", "1", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize("form", ["udpin://127.0.0.1:0", "udpin:127.0.0.1:0", "UDPIN://127.0.0.1:0"])
def test_mavsdk_and_pymavlink_listen_forms(form: str) -> None:
    p = _sitl("--mavlink", form)
    assert p.returncode == 0, p.stderr
    assert "on udpin:127.0.0.1:0," in p.stderr  # the banner shows the normalised endpoint
    assert json.loads(p.stdout.splitlines()[-1])["t_s"] == pytest.approx(1.0)


def test_mavsdk_udpout_form_reaches_the_client() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", 0))
        client.settimeout(30)
        port = client.getsockname()[1]
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "plume_pilot.cli",
                "sitl",
                "--speed",
                "50",
                "--duration",
                "2",
                "--mavlink",
                f"udpout://127.0.0.1:{port}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            data, _ = client.recvfrom(65535)  # the SITL's first frame
            out, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert data[0] == 0xFD  # MAVLink 2
    assert p.returncode == 0 and f"on udpout:127.0.0.1:{port}," in err, err


@pytest.mark.parametrize(
    "url,needle",
    [
        ("udpout://127.0.0.1:notaport", "port"),
        ("carrier-pigeon://coop:1", "carrier-pigeon://coop:1"),
    ],
)
def test_bad_connection_strings_exit_2(capsys: pytest.CaptureFixture, url: str, needle: str) -> None:
    assert main(["sitl", "--mavlink", url, "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "--mavlink" in err and needle in err and "Traceback" not in err


def test_a_link_that_fails_mid_run_exits_3_and_keeps_the_truth(
    monkeypatch: pytest.MonkeyPatch, tmp_path, capsys: pytest.CaptureFixture
) -> None:
    import errno

    import sim.sitl.launch
    from sim.sitl.link import LinkError

    class Failing:
        def run(self) -> dict:
            e = LinkError("udpout:127.0.0.1:9", OSError(errno.ENETUNREACH, "Network is unreachable"))
            e.final = {"type": "final", "t_s": 0.5, "link": {"tx_errors": 1}}
            raise e

        def request_stop(self, *_: object) -> None: ...

        def close(self) -> None: ...

    monkeypatch.setattr(sim.sitl.launch, "build_runner", lambda *a, **k: Failing())
    truth = tmp_path / "truth.jsonl"
    assert main(["sitl", "--mavlink", "udpout:127.0.0.1:9", "--truth", str(truth)]) == 3
    err = capsys.readouterr().err
    assert "udpout:127.0.0.1:9" in err and "Network is unreachable" in err and "Traceback" not in err
    records = [json.loads(line) for line in truth.read_text().splitlines()]
    assert records[-1]["type"] == "final" and records[-1]["link"]["tx_errors"] == 1


_SITL_LOADS = """
import json, sys
from sim.sitl.cli import main
rc = main(["--speed", "50", "--duration", "0.5", "--mavlink", "udpin:127.0.0.1:0", "--signing-key", "k",
           "--anemometer", "udp:127.0.0.1:9"])
print(json.dumps({"rc": rc, "pilot": sorted(m for m in sys.modules if m.split(".")[0] == "plume_pilot")}))
"""


def test_the_sitl_runs_without_loading_the_pilot() -> None:
    p = subprocess.run([sys.executable, "-c", _SITL_LOADS], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout.splitlines()[-1])
    assert rec == {"rc": 0, "pilot": []}, p.stderr
