"""Tests of the rig wire protocol against docs/protocol.md and independent CRC implementations."""

from __future__ import annotations

import ast
import binascii
import itertools
import json
import re
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from runtime.protocol import (
    MAX_FRAME_SIZE,
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    SYNC,
    Arm,
    Decoder,
    Disarm,
    Encoder,
    Fault,
    Heartbeat,
    Hello,
    Message,
    MessageType,
    Motors,
    RigState,
    Sensor,
    Status,
    crc16,
    encode,
)

PROTOCOL_DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
PROTOCOL_SOURCE = Path(__file__).resolve().parents[2] / "runtime" / "protocol.py"

ACCEL = (0.25, -0.5, -9.8125)
GYRO = (0.125, -0.0625, 1.5)

VECTORS_FILE = Path(__file__).resolve().parents[2] / "firmware" / "vectors.json"
WIRE = json.loads(VECTORS_FILE.read_text(encoding="utf-8"))
"""The wire format's one source of truth, read by these tests and by firmware/tests/test_core.c alike."""


def _message(vector: dict[str, Any]) -> Message:
    """The message a vector's fields describe, built here field by field."""
    f, seq = vector["fields"], vector["seq"]
    kind = vector["message"]
    if kind == "SENSOR":
        attitude = tuple(f["attitude"]) if "attitude" in f else None
        return Sensor(f["timestamp_us"], tuple(f["accel"]), tuple(f["gyro"]), attitude, seq)  # type: ignore[arg-type]
    if kind == "MOTORS":
        return Motors(tuple(f["commands"]), seq)  # type: ignore[arg-type]
    if kind == "HEARTBEAT":
        return Heartbeat(f["counter"], seq)
    if kind == "STATUS":
        return Status(RigState(f["state"]), Fault(f["fault"]), f["rx_crc_errors"], seq)
    if kind == "HELLO":
        if not f:
            return Hello(seq=seq)
        return Hello(f["version"], RigState(f["state"]), Fault(f["fault"]), bool(f["attitude"]), f["sample_period_us"],
                     f["watchdog_ms"], f["idle_hold_ms"], f["status_period_ms"], f["idle"], f["name"], seq)  # fmt: skip
    return {"ARM": Arm, "DISARM": Disarm}[kind](seq)


# The frames of firmware/vectors.json (listed in docs/protocol.md §9). The hex was generated once by
# `encode` and its CRC checked against binascii.crc_hqx; from then on these bytes are the
# specification the rig is built to.
VECTORS: dict[str, tuple[Message, str]] = {v["id"]: (_message(v), v["frame"]) for v in WIRE["vectors"]}


def crc16_bitwise(data: bytes) -> int:
    """The C reference of docs/protocol.md §3, transcribed bit by bit."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def raw_frame(type_id: int, payload: bytes, seq: int = 0) -> bytes:
    """A frame built by hand, with binascii's CRC, for types and lengths `encode` refuses."""
    body = struct.pack("<BHB", type_id, seq, len(payload)) + payload
    return SYNC + body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def doc_vectors() -> dict[str, str]:
    """The id -> hex rows of the test-vector table in docs/protocol.md."""
    text = PROTOCOL_DOC.read_text(encoding="utf-8")
    table = text.split("<!-- test-vectors: begin -->")[1].split("<!-- test-vectors: end -->")[0]
    return dict(re.findall(r"^\| (\w+) \|[^|]*\| `([0-9a-f ]+)` \|$", table, flags=re.MULTILINE))


# --- strategies ---------------------------------------------------------------------------------

u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFF_FFFF)
f32 = st.floats(width=32, allow_nan=False)
vec3 = st.tuples(f32, f32, f32)
pwm = st.floats(0.0, 180.0, width=32)

messages: st.SearchStrategy[Message] = st.one_of(
    st.builds(Sensor, timestamp_us=u32, accel=vec3, gyro=vec3, attitude=st.none() | vec3, seq=u16),
    st.builds(Motors, commands=st.tuples(pwm, pwm, pwm, pwm), seq=u16),
    st.builds(Arm, seq=u16),
    st.builds(Disarm, seq=u16),
    st.builds(Heartbeat, counter=u32, seq=u16),
    st.builds(Status, state=st.integers(0, 255), fault=st.integers(0, 255), rx_crc_errors=u16, seq=u16),
    st.builds(
        Hello,
        version=st.integers(0, 255),  # 0 included: an answer saying version 0 is still an answer
        state=st.integers(0, 255),
        fault=st.integers(0, 255),
        attitude=st.booleans(),
        sample_period_us=u16,
        watchdog_ms=u16,
        idle_hold_ms=u16,
        status_period_ms=u16,
        idle=f32,
        name=st.text("abcxyz-0123", max_size=12),
        seq=u16,
    ),
)


def sequenced(batch: list[Message]) -> tuple[list[Message], list[bytes]]:
    """`batch` restamped with consecutive sequence numbers, and the matching frames."""
    tx = Encoder()
    frames = [tx.encode(msg) for msg in batch]
    return [Decoder().feed(frame)[0] for frame in frames], frames


# --- CRC ----------------------------------------------------------------------------------------


def test_crc_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1
    assert crc16_bitwise(b"123456789") == 0x29B1


@given(st.binary(max_size=200))
def test_crc_agrees_with_independent_implementations(data: bytes) -> None:
    assert crc16(data) == binascii.crc_hqx(data, 0xFFFF) == crc16_bitwise(data)


# --- test vectors -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_vector_encodes_to_its_bytes(name: str) -> None:
    msg, hex_frame = VECTORS[name]
    assert encode(msg).hex(" ") == hex_frame


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_vector_crc_is_ccitt_false(name: str) -> None:
    frame = bytes.fromhex(VECTORS[name][1])
    (crc,) = struct.unpack("<H", frame[-2:])
    assert crc == binascii.crc_hqx(frame[2:-2], 0xFFFF) == crc16_bitwise(frame[2:-2])


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_vector_decodes_to_its_message(name: str) -> None:
    msg, hex_frame = VECTORS[name]
    assert Decoder().feed(bytes.fromhex(hex_frame)) == [msg]


def test_document_lists_exactly_these_vectors() -> None:
    assert doc_vectors() == {name: hex_frame for name, (_, hex_frame) in VECTORS.items()}


def test_the_message_table_is_the_code_s() -> None:
    table = {m["name"]: (m["type"], m["lengths"]) for m in WIRE["messages"]}
    assert {t.name: int(t) for t in MessageType} == {name: type_id for name, (type_id, _) in table.items()}
    for name, (type_id, lengths) in table.items():
        for length in range(MAX_PAYLOAD + 1):
            parsed = Decoder().feed(raw_frame(type_id, bytes(length)))
            assert bool(parsed) == (length in lengths), (name, length)
    assert WIRE["protocol_version"] == PROTOCOL_VERSION and WIRE["max_payload"] == MAX_PAYLOAD
    assert crc16(WIRE["crc"]["check_input"].encode()) == WIRE["crc"]["check"] == 0x29B1


@pytest.mark.parametrize("stream", WIRE["streams"], ids=lambda s: s["id"])
def test_a_stream_of_the_shared_file_decodes_to_its_frames(stream: dict[str, Any]) -> None:
    decoder = Decoder()
    got = decoder.feed(bytes.fromhex(stream["bytes"]))
    assert got == [VECTORS[name][0] for name in stream["frames"]]
    if "crc_errors" in stream:
        assert decoder.crc_errors == stream["crc_errors"]
    if "malformed" in stream:
        assert decoder.malformed_frames == stream["malformed"]


# --- round trip ---------------------------------------------------------------------------------


@given(messages)
def test_every_message_round_trips(msg: Message) -> None:
    frame = encode(msg)
    decoder = Decoder()
    assert decoder.feed(frame) == [msg]
    assert len(frame) <= MAX_FRAME_SIZE
    assert frame[2] == msg.TYPE
    assert (decoder.crc_errors, decoder.malformed_frames, decoder.discarded_bytes) == (0, 0, 0)


@given(st.lists(messages, max_size=20))
def test_a_stream_of_frames_decodes_in_order(batch: list[Message]) -> None:
    expected, frames = sequenced(batch)
    decoder = Decoder()
    assert decoder.feed(b"".join(frames)) == expected
    assert (decoder.frames, decoder.discarded_bytes) == (len(batch), 0)
    assert decoder.dropped_frames == 0
    assert decoder.buffered == 0


def test_sensor_length_signals_attitude() -> None:
    assert len(encode(Sensor(0, ACCEL, GYRO))) == 8 + 28
    assert len(encode(Sensor(0, ACCEL, GYRO, (0.0, 0.0, 0.0)))) == 8 + 40


def test_status_keeps_codes_it_does_not_know() -> None:
    (status,) = Decoder().feed(raw_frame(MessageType.STATUS, bytes([7, 200, 0, 0])))
    assert isinstance(status, Status)
    assert (status.state, status.fault) == (7, 200)
    (known,) = Decoder().feed(encode(Status(1, 1)))
    assert isinstance(known, Status)
    assert known.state is RigState.ARMED
    assert known.fault is Fault.WATCHDOG


def test_non_finite_sensor_data_decodes() -> None:
    frame = raw_frame(MessageType.SENSOR, struct.pack("<I6f", 5, float("nan"), 0, 0, 0, 0, float("inf")))
    (sensor,) = Decoder().feed(frame)
    assert isinstance(sensor, Sensor)
    assert sensor.accel[0] != sensor.accel[0]
    assert sensor.gyro[2] == float("inf")


# --- encoder ------------------------------------------------------------------------------------


def test_encoder_stamps_consecutive_sequence_numbers_and_wraps() -> None:
    tx = Encoder(seq=65534)
    seqs = [Decoder().feed(tx.encode(Heartbeat(counter=n, seq=999)))[0].seq for n in range(3)]
    assert seqs == [65534, 65535, 0]


@pytest.mark.parametrize(
    "bad",
    [
        Motors((90.0, 90.0, 90.0, 180.5)),
        Motors((-1.0, 90.0, 90.0, 90.0)),
        Motors((float("nan"), 90.0, 90.0, 90.0)),
        Heartbeat(counter=2**32),
        Heartbeat(counter=-1),
        Heartbeat(counter=1, seq=65536),
        Sensor(0, (1e39, 0.0, 0.0), GYRO),
        Sensor(2**32, ACCEL, GYRO),
        Sensor(0, (0.0, 0.0), GYRO),  # type: ignore[arg-type]
        Status(256),
    ],
    ids=repr,
)
def test_encode_refuses_fields_that_do_not_fit(bad: Message) -> None:
    with pytest.raises(ValueError):
        encode(bad)


# --- decoder robustness -------------------------------------------------------------------------


@given(st.lists(st.tuples(messages, st.binary(max_size=80)), min_size=1, max_size=12))
def test_decoder_resynchronises_after_garbage_between_frames(pairs: list[tuple[Message, bytes]]) -> None:
    expected, frames = sequenced([msg for msg, _ in pairs])
    stream = b"".join(garbage + frame for (_, garbage), frame in zip(pairs, frames, strict=True))
    decoder = Decoder()
    assert decoder.feed(stream) == expected
    assert decoder.dropped_frames == 0


def test_garbage_resembling_a_header_does_not_hide_the_next_frame() -> None:
    msg, hex_frame = VECTORS["heartbeat"]
    # a false sync that claims a 64-byte payload, a false sync cut short, a lone first sync byte
    garbage = b"\xa5\x5a\x01\x00\x00\x40" + b"\xa5\x5a\x05" + b"\xa5"
    decoder = Decoder()
    assert decoder.feed(garbage + bytes.fromhex(hex_frame) * 8) == [msg] * 8


def test_a_crc_ending_in_the_first_sync_byte_is_not_kept_as_one() -> None:
    frame = encode(Disarm(seq=17473))
    assert frame.endswith(SYNC[:1])
    decoder = Decoder()
    assert decoder.feed(frame) == [Disarm(seq=17473)]
    assert (decoder.buffered, decoder.discarded_bytes) == (0, 0)


def test_a_false_header_does_not_delay_a_complete_frame_behind_it() -> None:
    msg, hex_frame = VECTORS["heartbeat"]
    decoder = Decoder()
    assert decoder.feed(b"\xa5\x5a\x01\x00\x00\x40" + bytes.fromhex(hex_frame)) == [msg]
    assert decoder.buffered == 0


@pytest.mark.parametrize("bit", range(8 * len(bytes.fromhex(VECTORS["motors"][1]))))
def test_every_single_bit_flip_is_detected(bit: int) -> None:
    before, after = Heartbeat(counter=1), Sensor(7, ACCEL, GYRO, (0.0, 0.0, 0.0))
    tx = Encoder(seq=10)
    head, target, *tail = [tx.encode(m) for m in (before, VECTORS["motors"][0], after, after, after)]
    corrupted = bytearray(target)
    corrupted[bit // 8] ^= 1 << (bit % 8)
    decoder = Decoder()
    decoded = decoder.feed(head + bytes(corrupted) + b"".join(tail))
    assert [type(m) for m in decoded] == [Heartbeat, Sensor, Sensor, Sensor]
    assert decoder.dropped_frames == 1
    a_candidate_was_checked = bit // 8 >= len(SYNC) and corrupted[5] <= MAX_PAYLOAD
    assert (decoder.crc_errors >= 1) == a_candidate_was_checked


@given(messages, st.data())
def test_a_flipped_bit_in_any_frame_is_counted(msg: Message, data: st.DataObject) -> None:
    frame = bytearray(encode(msg))
    bit = data.draw(st.integers(len(SYNC) * 8, len(frame) * 8 - 1), label="bit")
    frame[bit // 8] ^= 1 << (bit % 8)
    followers, filler = sequenced([Motors((0.0, 0.0, 0.0, 0.0))] * 4)
    decoder = Decoder()
    assert decoder.feed(bytes(frame) + b"".join(filler)) == followers
    assert decoder.crc_errors >= 1 or frame[5] > MAX_PAYLOAD


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_a_frame_fed_byte_by_byte_decodes(name: str) -> None:
    msg, hex_frame = VECTORS[name]
    decoder = Decoder()
    frame = bytes.fromhex(hex_frame)
    out = [m for i in range(len(frame)) for m in decoder.feed(frame[i : i + 1])]
    assert out == [msg]
    assert decoder.buffered == 0


@given(st.lists(messages, min_size=1, max_size=8), st.data())
def test_any_chunking_decodes_the_same(batch: list[Message], data: st.DataObject) -> None:
    expected, frames = sequenced(batch)
    stream = b"".join(frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=30), label="cuts"))
    bounds = [0, *cuts, len(stream)]
    decoder = Decoder()
    out = [m for a, b in itertools.pairwise(bounds) for m in decoder.feed(stream[a:b])]
    assert out == expected


def test_sequence_gaps_are_counted_as_dropped_frames() -> None:
    decoder = Decoder()
    for seq in (0, 1, 2, 5, 6, 65534, 65535, 0, 1, 3):
        decoder.feed(encode(Heartbeat(counter=seq, seq=seq)))
    # 2 -> 5 loses 2; 6 -> 65534 is too far to be a drop; 65535 -> 0 wraps; 1 -> 3 loses 1
    assert decoder.dropped_frames == 3
    assert decoder.sequence_resets == 1


def test_backwards_and_repeated_sequence_numbers_are_resets_not_drops() -> None:
    decoder = Decoder()
    for seq in (100, 101, 101, 50):
        decoder.feed(encode(Arm(seq=seq)))
    assert (decoder.dropped_frames, decoder.sequence_resets) == (0, 2)


def test_frames_rejected_by_crc_show_as_dropped() -> None:
    tx = Encoder()
    frames = [bytearray(tx.encode(Heartbeat(counter=n))) for n in range(5)]
    frames[2][-1] ^= 0xFF
    decoder = Decoder()
    assert [m.seq for m in decoder.feed(b"".join(frames))] == [0, 1, 3, 4]
    assert (decoder.crc_errors, decoder.dropped_frames) == (1, 1)


def test_valid_frames_of_unknown_type_or_wrong_length_are_skipped_and_counted() -> None:
    decoder = Decoder()
    stream = (
        raw_frame(0x7F, b"future", seq=0)
        + raw_frame(MessageType.HEARTBEAT, b"\x01\x02\x03", seq=1)
        + raw_frame(MessageType.SENSOR, bytes(32), seq=2)
        + encode(Disarm(seq=3))
    )
    assert decoder.feed(stream) == [Disarm(seq=3)]
    assert (decoder.frames, decoder.malformed_frames, decoder.crc_errors) == (4, 3, 0)
    assert decoder.dropped_frames == 0


def test_an_over_long_length_is_not_waited_for() -> None:
    decoder = Decoder()
    assert decoder.feed(raw_frame(0x01, bytes(MAX_PAYLOAD + 1)) + encode(Arm())) == [Arm()]


@given(st.binary(max_size=2000))
def test_decoder_never_raises_and_stays_bounded_on_any_bytes(data: bytes) -> None:
    decoder = Decoder()
    decoder.feed(data)
    assert decoder.buffered < MAX_FRAME_SIZE


def test_buffer_stays_bounded_when_fed_garbage_forever() -> None:
    decoder = Decoder()
    chunks = [
        bytes(range(256)) * 4,
        (SYNC + b"\x01\x00\x00\x40") * 150,  # endless headers promising 64-byte payloads
        SYNC * 500,
        b"\xa5" * 1000,
    ]
    for i in range(400):
        assert decoder.feed(chunks[i % len(chunks)]) == []
        assert decoder.buffered < MAX_FRAME_SIZE
    assert decoder.crc_errors > 0
    assert decoder.feed(encode(Disarm(seq=9))) == [Disarm(seq=9)]


# --- the module stays light ---------------------------------------------------------------------


def test_protocol_imports_only_the_standard_library_it_needs() -> None:
    tree = ast.parse(PROTOCOL_SOURCE.read_text(encoding="utf-8"))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert imported <= {"__future__", "dataclasses", "enum", "math", "struct", "typing"}
