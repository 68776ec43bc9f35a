"""The one MAVLink 2 signing implementation both ends use (plume_common.signing): keys from
hex or a passphrase, and the same bad-key message from both command lines."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from plume_common.signing import SIGNING_EPOCH_S, key_from_passphrase, parse_signing_key, signing_timestamp
from plume_pilot.cli import main


def test_64_hex_digits_are_the_raw_key_anything_else_a_passphrase() -> None:
    raw = bytes(range(32))
    assert parse_signing_key(raw.hex()) == raw
    assert parse_signing_key(f"  {raw.hex().upper()}\n") == raw
    not_hex = "z" * 64
    assert parse_signing_key(not_hex) == hashlib.sha256(not_hex.encode()).digest()
    assert parse_signing_key("secret") == key_from_passphrase("secret") == hashlib.sha256(b"secret").digest()


@pytest.mark.parametrize("text", ["", "   "])
def test_an_empty_key_is_a_value_error(text: str) -> None:
    with pytest.raises(ValueError, match="empty key"):
        parse_signing_key(text)


def test_signing_timestamps_count_10_us_from_2015() -> None:
    assert signing_timestamp(SIGNING_EPOCH_S + 1.5) == 150_000
    assert signing_timestamp(0.0) == 0  # a clock before the epoch: never negative


@pytest.mark.parametrize("face", ["fly", "sitl"])
def test_both_command_lines_name_an_empty_key_once(
    face: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    extra = ["--log", str(tmp_path)] if face == "fly" else ["--truth", str(tmp_path / "truth.jsonl")]
    assert main([face, "--signing-key", " ", *extra]) == 2
    err = capsys.readouterr().err
    assert f"plume-pilot {face}: error: --signing-key: empty key" in err
    assert err.count("--signing-key") == 1
