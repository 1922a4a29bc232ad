"""The firmware's portable C modules (CRC, COBS, framing, scheduler, commands) under the host
compiler (``make -C firmware host-test`` builds and runs firmware/test/test_host.c), and the
host's side of the same protocol in rig/protocol.py."""

import ctypes
import random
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


def crc16_bitwise(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE by its definition, one bit at a time: the host's implementation
    before it became binascii.crc_hqx, kept as the reference it must equal."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def random_inputs(n: int, max_len: int, seed: int) -> list[bytes]:
    rng = random.Random(seed)
    # Lengths from 0, a few of them all zeros or all ones (the CRC's corner cases).
    inputs = [b"", b"\x00" * 20, b"\xff" * 20]
    inputs += [rng.randbytes(rng.randint(0, max_len)) for _ in range(n)]
    return inputs


def test_crc_equals_the_bitwise_division_on_random_inputs():
    rng = random.Random(2)
    for data in random_inputs(5000, 300, seed=1):
        assert P.crc16(data) == crc16_bitwise(data), data.hex()
        start = rng.randrange(0x10000)  # a CRC carried on from an earlier chunk
        assert P.crc16(data, start) == crc16_bitwise(data, start), (data.hex(), start)


def test_crc_equals_the_firmware_crc16_c_on_random_inputs(tmp_path):
    # The firmware's own src/crc16.c, compiled for the host and called through ctypes: the
    # host must compute exactly what the MCU checks.
    if shutil.which("cc") is None:
        pytest.fail("cc is missing: `make debs` installs the build tools")
    lib = tmp_path / "libcrc16.so"
    subprocess.run(
        ["cc", "-O2", "-shared", "-fPIC", f"-I{FIRMWARE / 'src'}", "-o", str(lib)]
        + [str(FIRMWARE / "src" / "crc16.c")],
        check=True,
        capture_output=True,
    )
    firmware_crc16 = ctypes.CDLL(str(lib)).crc16
    firmware_crc16.argtypes = [ctypes.c_char_p, ctypes.c_uint8]
    firmware_crc16.restype = ctypes.c_uint16
    for data in random_inputs(5000, 255, seed=3):  # the firmware takes a u8 length
        assert P.crc16(data) == firmware_crc16(data, len(data)), data.hex()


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
