"""Wire protocol of the actuator firmware (``firmware/PROTOCOL.md``): host side.

A frame is ``COBS(payload + CRC-16 little endian) + 0x00``. The CRC is CRC-16/CCITT-FALSE
(polynomial 0x1021, initial value 0xFFFF), the same code as ``firmware/src/crc16.c``.
Commands start with the magic byte 0xB1, acknowledgements with 0xB2; all integers are little
endian and times are Timer1 ticks of 0.5 us (:data:`TICKS_PER_S`).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field

from rig.limits import FIRMWARE as _FW

# The firmware's own numbers, read from firmware/src/config.h (rig/limits.py).
TICKS_PER_S = _FW.ticks_per_s
PROTOCOL_VERSION = _FW.protocol_version
# The shortest delay after a sync edge that a fire keeps (MIN_DELAY_TICKS, reported by
# STATUS as ``min_delay_s``): a shorter one, 0 included, fires at edge + MIN_DELAY_S.
MIN_DELAY_TICKS = _FW.min_delay_ticks
MIN_DELAY_S = MIN_DELAY_TICKS / TICKS_PER_S
MAGIC_CMD = 0xB1
MAGIC_ACK = 0xB2
OUT_ALL = 0xFF
OUTPUT_INDEX = {"left": 0, "right": 1, "start": 2}

PING, STATUS, PRESS, RELEASE, FIRE, CANCEL, SET_LIMITS, HOLD = range(1, 9)
COMMAND_NAMES = {
    PING: "ping",
    STATUS: "status",
    PRESS: "press",
    RELEASE: "release",
    FIRE: "fire",
    CANCEL: "cancel",
    SET_LIMITS: "set_limits",
    HOLD: "hold",
}
# Argument layout after magic, seq, cmd (struct format, little endian).
ARG_FORMATS = {
    PING: "",
    STATUS: "",
    PRESS: "<BI",
    RELEASE: "<B",
    FIRE: "<BIII",
    CANCEL: "<B",
    SET_LIMITS: "<HIII",
    HOLD: "<B",
}

ACK_DUPLICATE = 0x80
ACK_DELAY_CLAMPED = 0x40  # a FIRE accepted with its delay raised to MIN_DELAY_TICKS
STATUS_TEXT = {
    0: "ok",
    2: "bad output",
    3: "bad length",
    4: "unknown command",
    5: "late: the frame's edge plus the delay has already passed",
    6: "frame gone: older than the firmware's 8 remembered sync edges, or never captured",
    7: "busy: the output's schedule is full",
    8: "bad value",
    9: f"too far: delay over {_FW.max_delay_s:g} s or frame over {_FW.max_frames_ahead} frames"
    " ahead",
}
STATUS_COUNTERS = (
    "frames_ok",
    "malformed",
    "duplicates",
    "errors",
    "late_drops",
    "busy_drops",
    "clamped",
    "hb_expiries",
    "rx_overruns",
    "delay_clamped",
    "asap_late",
)
_ACK_HEADER = struct.Struct("<BHBBII")
_STATUS_BODY = struct.Struct("<BHBBBH3II11H")


class ProtocolError(ValueError):
    """Bytes that are not a valid frame; the message says what is wrong."""


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``crc16(b"123456789") == 0x29B1``).

    The standard library's CRC-CCITT (polynomial 0x1021, not reflected, no final xor) with
    0xFFFF as its start: the same function as firmware/src/crc16.c (checked against it and
    against a bit-by-bit division in tests/test_firmware_host.py); ~100x faster than that
    division in Python on a 19-byte FIRE (0.08 us against 9 us), ~200x on 300 bytes."""
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """COBS encoding of ``data``: the result holds no zero byte (no delimiter appended)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(byte)
        code += 1
        if code == 0xFF:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ProtocolError on input that is not COBS."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > len(data):
            raise ProtocolError(f"not COBS: code {code} at byte {i - 1} of {len(data)}")
        block = data[i : i + code - 1]
        if 0 in block:
            raise ProtocolError("not COBS: a zero byte inside a frame")
        out += block
        i += code - 1
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """Wire bytes of one payload: CRC appended, COBS encoded, 0x00 delimiter."""
    return cobs_encode(payload + struct.pack("<H", crc16(payload))) + b"\x00"


def decode_frame(encoded: bytes) -> bytes:
    """Payload of one frame's encoded bytes (delimiter stripped); ProtocolError if bad."""
    raw = cobs_decode(encoded)
    if len(raw) < 3:
        raise ProtocolError(f"frame of {len(raw)} bytes is shorter than a CRC")
    body, (got,) = raw[:-2], struct.unpack("<H", raw[-2:])
    if crc16(body) != got:
        raise ProtocolError(
            f"CRC mismatch: frame says {got:#06x}, content gives {crc16(body):#06x}"
        )
    return body


def encode_command(seq: int, cmd: int, *args: int) -> bytes:
    """Wire bytes of command ``cmd`` (PING ... HOLD) with sequence number ``seq``."""
    if cmd not in ARG_FORMATS:
        raise ValueError(f"unknown command {cmd}; known: {sorted(COMMAND_NAMES)}")
    fmt = ARG_FORMATS[cmd]
    try:
        packed = struct.pack(fmt, *args) if fmt else b""
    except struct.error as exc:
        raise ValueError(f"{COMMAND_NAMES[cmd]} takes arguments {fmt!r}: {exc}") from exc
    if fmt == "" and args:
        raise ValueError(f"{COMMAND_NAMES[cmd]} takes no arguments, got {args}")
    return encode_frame(struct.pack("<BHB", MAGIC_CMD, seq & 0xFFFF, cmd) + packed)


@dataclass(frozen=True)
class Ack:
    """One acknowledgement: the command's sequence number, its outcome and the firmware's
    time (ticks) and frame counter when it handled the command."""

    seq: int
    cmd: int
    status: int
    duplicate: bool
    mcu_ticks: int
    frame: int
    body: bytes = b""
    delay_clamped: bool = False  # a FIRE that fires at edge + MIN_DELAY_S, not its delay

    @property
    def ok(self) -> bool:
        return self.status == 0

    @property
    def mcu_time_s(self) -> float:
        return self.mcu_ticks / TICKS_PER_S

    def error_text(self) -> str:
        return STATUS_TEXT.get(self.status, f"status {self.status}")


def decode_ack(payload: bytes) -> Ack:
    """Parses an acknowledgement payload (from :func:`decode_frame`)."""
    if len(payload) < _ACK_HEADER.size or payload[0] != MAGIC_ACK:
        raise ProtocolError(f"not an acknowledgement: {payload.hex()}")
    magic, seq, kind, status, ticks, frame = _ACK_HEADER.unpack_from(payload)
    return Ack(
        seq=seq,
        cmd=kind & 0x7F,
        status=status & ~(ACK_DUPLICATE | ACK_DELAY_CLAMPED),
        duplicate=bool(status & ACK_DUPLICATE),
        delay_clamped=bool(status & ACK_DELAY_CLAMPED),
        mcu_ticks=ticks,
        frame=frame,
        body=payload[_ACK_HEADER.size :],
    )


def decode_status(body: bytes) -> dict:
    """The STATUS acknowledgement's body as a dict (firmware version, limits, counters)."""
    if len(body) != _STATUS_BODY.size:
        hint = (
            ": a protocol 1 firmware (1.0, no minimum delay); flash the current one "
            "(make -C firmware, firmware/build/firmware.hex)"
            if len(body) == 38
            else ""
        )
        raise ProtocolError(f"status body of {len(body)} bytes, expected {_STATUS_BODY.size}{hint}")
    v = _STATUS_BODY.unpack(body)
    proto, fw, reset, outputs, flags, hb_ms = v[:6]
    holds, min_delay, counters = v[6:9], v[9], v[10:]
    return {
        "protocol": proto,
        "firmware": f"{fw >> 8}.{fw & 0xFF}",
        "reset_cause": reset,
        "pressed": [name for name, i in OUTPUT_INDEX.items() if outputs >> i & 1],
        "host_lost": bool(flags & 1),
        "heartbeat_timeout_s": hb_ms / 1000,
        "max_hold_s": {name: holds[i] / TICKS_PER_S for name, i in OUTPUT_INDEX.items()},
        "min_delay_s": min_delay / TICKS_PER_S,
        "counters": dict(zip(STATUS_COUNTERS, counters, strict=True)),
    }


@dataclass
class Deframer:
    """Splits a byte stream at 0x00 delimiters into payloads; counts frames it drops."""

    max_frame: int = 256
    dropped: int = 0
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[bytes]:
        """Payloads of the frames that ``data`` completes (bad frames are counted, skipped)."""
        out = []
        for byte in data:
            if byte != 0:
                if len(self._buf) <= self.max_frame:
                    self._buf.append(byte)
                continue
            if self._buf:
                try:
                    if len(self._buf) > self.max_frame:
                        raise ProtocolError("frame too long")
                    out.append(decode_frame(bytes(self._buf)))
                except ProtocolError:
                    self.dropped += 1
            self._buf.clear()
        return out


def seconds_to_ticks(seconds: float, what: str) -> int:
    """Ticks of ``seconds`` (rounded), refusing negative or non-finite values by name."""
    if not seconds >= 0 or seconds == float("inf"):
        raise ValueError(f"{what} must be a finite number of seconds >= 0, got {seconds!r}")
    ticks = round(seconds * TICKS_PER_S)
    if ticks > 0xFFFFFFFF:
        raise ValueError(f"{what} = {seconds} s does not fit the protocol's 32-bit tick count")
    return ticks
