"""Wire protocol: packet layout, round trips, malformed packets, the stream reader."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd.device import protocol as P
from falconlfd.units import FIRMWARE_LIMIT, FIRMWARE_SIGN, model_to_firmware


def test_layout_least_significant_nibble_first():
    # value 1 -> nibbles 1, 0, 0, 0 -> 'B', 'A', 'A', 'A'; info 0 -> 'A'; then 'A>'
    assert P.encode_command((1, 0, 0), 0) == b"<BAAA" + b"AAAA" * 2 + b"A" + b"A>"
    # 0x1234 -> nibbles 4, 3, 2, 1
    assert P.encode_command((0, 0x1234, 0), 0)[5:9] == bytes((0x41 + 4, 0x41 + 3, 0x41 + 2, 0x41 + 1))
    # -1 is 0xFFFF in two's complement: 'PPPP'
    assert P.encode_command((0, 0, -1), 0)[9:13] == b"PPPP"
    # LEDs and homing mode in the info byte
    assert P.encode_command((0, 0, 0), P.LED_GREEN | P.HOMING_MODE)[13] == 0x41 + 0x03


def test_round_trip_seeded_random():
    rng = np.random.default_rng(7)
    for _ in range(500):
        v = tuple(int(x) for x in rng.integers(-32768, 32768, 3))
        info = int(rng.integers(0, 0x80))
        assert P.decode_status(P.encode_status(v, info)) == (*v, info)
        cinfo = info & 0x0F
        assert P.decode_command(P.encode_command(v, cinfo)) == (*v, cinfo)


def test_status_info_carries_buttons_and_homed_flags():
    e0, e1, e2, info = P.decode_status(P.encode_status((-520, 3, 7), 0x70 | 0x5))
    assert info & P.BUTTONS_MASK == 0x5
    assert info & P.HOMED_ALL == P.HOMED_ALL


@pytest.mark.parametrize("forces", [(32768, 0, 0), (0, -32769, 0)])
def test_encode_refuses_wraparound(forces):
    with pytest.raises(ValueError, match="signed 16-bit"):
        P.encode_command(forces, 0)


def test_encode_refuses_bad_info():
    with pytest.raises(ValueError, match="info"):
        P.encode_command((0, 0, 0), 0x10)


def test_torque_conversion_is_the_units_function_and_clamps():
    # the one place of sign, scale and clamp; a huge torque must not wrap around
    expected = (FIRMWARE_SIGN * FIRMWARE_LIMIT, -FIRMWARE_SIGN * FIRMWARE_LIMIT, FIRMWARE_SIGN * 10)
    assert model_to_firmware([1e6, -1e6, 10.4]) == expected
    p = P.encode_command(model_to_firmware([1e9, 0, 0]), 0)
    assert P.decode_command(p)[0] == FIRMWARE_SIGN * FIRMWARE_LIMIT


def _bad_variants(good: bytes):
    yield "frame end", good[:15] + b"?"
    yield "frame start", b"(" + good[1:]
    yield "nibble", good[:3] + b"0" + good[4:]
    yield "info range", good[:13] + b"\xff" + good[14:]
    yield "short", good[:12]
    yield "long", good + b"A"


def test_malformed_packets_are_rejected():
    good = P.encode_status((100, -200, 300), 0x71)
    assert P.is_packet(good)
    for what, bad in _bad_variants(good):
        assert not P.is_packet(bad), what
        with pytest.raises(ValueError, match="malformed"):
            P.decode_status(bad)


def test_reader_resynchronises_and_counts():
    a = P.encode_status((1, 2, 3), 0x70)
    b = P.encode_status((-4, -5, -6), 0x71)
    r = P.PacketReader()
    # junk, a truncated packet, a packet with a bad frame end, then two good ones split across feeds
    stream = b"\x00\x13zz" + a[:9] + a[:15] + b"?" + a + b[:7]
    r.feed(stream)
    assert r.pop() == a
    assert r.pop() is None  # b is incomplete
    r.feed(b[7:])
    assert r.pop() == b
    assert r.pop() is None
    assert r.malformed == 2
    assert r.junk == 4 + 9 + 16


def test_reader_random_streams():
    rng = np.random.default_rng(3)
    junk_alphabet = bytes(range(0x00, 0x3C))  # no '<': junk cannot start a frame
    for _ in range(50):
        packets = [P.encode_status(tuple(int(x) for x in rng.integers(-32768, 32768, 3)),
                                   int(rng.integers(0, 0x80))) for _ in range(5)]
        stream = bytearray()
        for p in packets:
            stream += bytes(rng.choice(list(junk_alphabet), int(rng.integers(0, 6))).astype(np.uint8))
            stream += p
        r = P.PacketReader()
        got = []
        i = 0
        while i < len(stream):
            n = int(rng.integers(1, 20))
            r.feed(bytes(stream[i:i + n]))
            i += n
            while (p := r.pop()) is not None:
                got.append(p)
        assert got == packets
