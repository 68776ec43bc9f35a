"""MAVSDK 4.x (the native binding) against the SITL's MAVLink FTP over loopback, both
flavours: list the root and the log directory, download the flight log (plain and burst),
and paths outside the tree answered as an
error, never a hang. Waits are on MAVSDK callbacks with timeouts."""

from __future__ import annotations

import pytest
from mavsdk.plugins.ftp import Ftp, FtpError, FtpResult
from mavsdk_util import Finished, mavsdk_sitl
from sitl_util import read_truth

from sim.sitl.flight_log import LOG_NAME

LOG_DIR = {"px4": "log", "ardupilot": "logs"}


def _download(ftp: Ftp, remote: str, local_dir: str, burst: bool) -> FtpResult:
    done = Finished(FtpResult.NEXT)
    ftp.download_async(remote, local_dir, burst, done)
    return done.wait(30.0, f"download of {remote}")


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mavsdk_lists_downloads_and_checks_the_flight_log(tmp_path, flavour):
    truth = tmp_path / "truth.jsonl"
    with mavsdk_sitl(tmp_path, "--autopilot", flavour, "--speed", "3", "--truth", str(truth)) as system:
        ftp = Ftp(system)
        if flavour == "px4":
            # MAVSDK 4.1 lists with ListDirectoryWithTime (opcode 16) first; PX4 1.14 answers
            # UnknownCommand and MAVSDK falls back to ListDirectory
            root = ftp.list_directory("/")
            assert [e.name for e in root.entries] == ["etc", LOG_DIR[flavour]]  # etc: metadata
            (entry,) = ftp.list_directory(f"/{LOG_DIR[flavour]}").entries
            assert entry.name == LOG_NAME and entry.size_bytes > 0
            size0 = entry.size_bytes
        else:
            # GCS_FTP answers an opcode it does not know (16 included) with Fail, on which
            # MAVSDK 4.1 gives up: its listing does not work against ArduPilot
            with pytest.raises(FtpError) as e:
                ftp.list_directory("/")
            assert e.value.result == FtpResult.PROTOCOL_ERROR
            size0 = 1
        remote = f"/{LOG_DIR[flavour]}/{LOG_NAME}"
        for burst, sub in ((False, "plain"), (True, "burst")):
            local = tmp_path / sub
            local.mkdir()
            assert _download(ftp, remote, str(local), burst) == FtpResult.SUCCESS
            got = (local / LOG_NAME).read_bytes()
            assert len(got) >= size0 and got.endswith(b"\n")
            assert truth.read_bytes().startswith(got)  # the bytes --truth wrote, up to the open
        if flavour == "px4":  # MavlinkFTP::_workList ends an unopenable directory with EOF
            assert ftp.list_directory("/../..").entries == []
        assert _download(ftp, "/../etc/passwd", str(tmp_path), False) != FtpResult.SUCCESS
    assert read_truth(truth)[-1]["type"] == "final"
