"""ScienceMode2 framing, stuffing, checksum and payloads (no port needed)."""

from hypothesis import given, settings
from hypothesis import strategies as st

from tremorlab.fes import ChannelCommand, StimulationCommand
from tremorlab.fes.stimulators.sciencemode2 import (
    Command,
    Packet,
    PacketParser,
    ParseError,
    crc8,
    decode_channel_list_init,
    decode_channel_list_start,
    encode_channel_list_init,
    encode_channel_list_start,
    encode_packet,
    main_interval_ms,
)


def test_crc8_check_value() -> None:
    assert crc8(b"123456789") == 0xF4  # CRC-8, polynomial 0x07: the catalogue's check value
    assert crc8(b"") == 0


def test_a_watchdog_frame_byte_for_byte() -> None:
    # payload 00 04; crc8 = 0x1C (table entry 4 of polynomial 0x07), length 2; both escaped
    assert encode_packet(0, Command.WATCHDOG) == bytes.fromhex("f0 81 49 81 57 00 04 0f")


@settings(derandomize=True, max_examples=300)
@given(
    number=st.integers(0, 255),
    command=st.integers(0, 255),
    data=st.lists(st.integers(0, 255), max_size=30),
)
def test_any_packet_survives_framing_and_stuffing(
    number: int, command: int, data: list[int]
) -> None:
    frame = encode_packet(number, command, data)
    assert frame[0] == 0xF0 and frame[-1] == 0x0F
    assert 0xF0 not in frame[5:-1] and 0x0F not in frame[5:-1]  # the stuffed payload
    assert PacketParser().feed(frame) == [Packet(number, command, bytes(data))]
    # and byte by byte, after garbage, back to back
    parser = PacketParser()
    items = [i for b in b"\x0f\xf0\x00" + frame + frame for i in parser.feed(bytes([b]))]
    assert items[-2:] == [Packet(number, command, bytes(data))] * 2


def test_a_header_byte_that_looks_like_a_start_or_stop_byte_is_read_by_position() -> None:
    # find packets whose escaped checksum is 0xF0 (crc 0xA5) and 0x0F (crc 0x5A)
    found = {}
    for n in range(256):
        for cmd in (Command.WATCHDOG, Command.STOP_CHANNEL_LIST_MODE):
            frame = encode_packet(n, cmd)
            if frame[2] in (0xF0, 0x0F):
                found.setdefault(frame[2], (n, cmd, frame))
    assert set(found) == {0xF0, 0x0F}
    for n, cmd, frame in found.values():
        assert PacketParser().feed(frame) == [Packet(n, cmd, b"")]


def test_the_parser_resynchronises_and_reports_bad_frames() -> None:
    good = encode_packet(7, Command.INIT, [1])
    bad_crc = bytearray(encode_packet(8, Command.WATCHDOG))
    bad_crc[2] ^= 0x01
    parser = PacketParser()
    items = parser.feed(b"\x00\x13garbage" + good[:5] + good + bytes(bad_crc))
    items += parser.feed(encode_packet(9, Command.WATCHDOG)[:4])
    items += parser.feed(encode_packet(9, Command.WATCHDOG)[4:])
    kinds = [type(i).__name__ for i in items]
    assert kinds == ["ParseError", "Packet", "ParseError", "Packet"]
    assert isinstance(items[0], ParseError) and "start byte inside a frame" in items[0].reason
    assert isinstance(items[2], ParseError) and items[2].reason == "checksum mismatch"
    assert parser.errors == 2 and parser.packets == 2
    assert PacketParser().feed(bytes([0xF0, 0x81, 0x00, 0x81, 0x55 ^ 100]))[0].reason == (
        "declared length 100"
    )


def test_result_bytes_are_signed() -> None:
    assert Packet(0, Command.START_CHANNEL_LIST_MODE_ACK, bytes([0xFE])).signed() == -2
    assert Packet(0, Command.START_CHANNEL_LIST_MODE_ACK, bytes([0])).signed() == 0


def test_channel_list_payloads() -> None:
    assert main_interval_ms(30.0) == (65, 33.5)  # 30 Hz -> 33.5 ms, 29.85 Hz
    assert main_interval_ms(1000.0)[1] == 8.0  # the device's shortest period
    data = encode_channel_list_init([1, 2, 5], 30.0)
    assert data == [0, 0b10011, 0, 1, 0, 65, 0]
    assert decode_channel_list_init(bytes(data)) == ((1, 2, 5), 33.5)
    cmd = StimulationCommand((ChannelCommand(1, 20.0, 300.0), ChannelCommand(2, 0.0, 0.0)))
    start = encode_channel_list_start(cmd)
    assert start == [0, 1, 44, 20, 0, 0, 0, 0]  # 300 µs = 0x012C
    assert decode_channel_list_start(bytes(start), (1, 2)) == cmd


def test_start_data_round_down_to_whole_microseconds_and_milliamperes() -> None:
    # "Values are rounded down to whole µs and mA": never up, so nothing sent exceeds what
    # the safety layer allowed (300.7 µs is 300 = 0x012C, 20.9 mA is 20)
    command = StimulationCommand((ChannelCommand(1, 20.9, 300.7), ChannelCommand(2, 0.6, 99.99)))
    assert encode_channel_list_start(command) == [0, 0x01, 0x2C, 20, 0, 0x00, 99, 0]
