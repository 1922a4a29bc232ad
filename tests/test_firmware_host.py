"""The firmware's portable C modules (CRC, COBS, framing, scheduler, commands) under the host
compiler (``make -C firmware host-test`` builds and runs firmware/test/test_host.c), and the
host's side of the same protocol in rig/protocol.py."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from rig import protocol as P

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"


def test_firmware_host_unit_tests_pass():
    for tool in ("make", "cc"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is missing: `make debs` installs the build tools")
    done = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), "host-test"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    found = re.search(r"(\d+) checks, (\d+) failed", output)
    assert found, output
    assert int(found.group(1)) >= 200 and found.group(2) == "0", output


# ---- the host side of the same protocol (rig/protocol.py) ---------------------------------


def test_crc_matches_the_firmware_check_value():
    # firmware/test/test_host.c asserts the same value for src/crc16.c.
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16(b"") == 0xFFFF


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x00\x00\x00", bytes(range(256)) * 2, b"a" * 300])
def test_cobs_round_trip_has_no_zero(data):
    encoded = P.cobs_encode(data)
    assert 0 not in encoded
    assert P.cobs_decode(encoded) == data


def test_command_and_ack_layout():
    wire = P.encode_command(0x1234, P.FIRE, 1, 7, 4000, 2000)
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    payload = P.decode_frame(wire[:-1])
    assert payload == bytes([0xB1, 0x34, 0x12, P.FIRE, 1]) + (7).to_bytes(4, "little") + (
        4000
    ).to_bytes(4, "little") + (2000).to_bytes(4, "little")
    ack = P.decode_ack(bytes([0xB2, 0x34, 0x12, P.FIRE | 0x80, 0x85]) + bytes(8))
    assert ack.seq == 0x1234 and ack.cmd == P.FIRE and ack.duplicate and ack.status == 5
    assert "late" in ack.error_text()
    with pytest.raises(P.ProtocolError, match="CRC mismatch"):
        P.decode_frame(wire[:-2] + bytes([wire[-2] ^ 1]))
    with pytest.raises(ValueError, match="fire takes arguments"):
        P.encode_command(1, P.FIRE, 1)


def test_deframer_counts_bad_frames_and_resynchronises():
    good = P.encode_command(1, P.PING)
    d = P.Deframer()
    out = d.feed(b"\x17\x42\x00" + good[:3] + b"\x00" + b"\x00" + good)
    assert out == [P.decode_frame(good[:-1])] and d.dropped == 2
