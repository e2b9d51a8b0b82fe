"""Bad input on the wire at full line rate never crashes or hangs the firmware build, nor moves its motors.

Truncated frames, wrong lengths with valid CRCs, length bytes above 64, runs of sync bytes and
random bytes, paced at 230400 baud (23 bytes per ms), for QUADTUNE_FUZZ_SECONDS (default 6 s per
phase; set it to 60 for the issue's minute). Seeded. Disarmed, the motors must stay at 0 throughout;
armed and fed valid MOTORS frames between the garbage, every output must be a commanded value, and
when the commands stop the rig must go to idle and then off.
"""

from __future__ import annotations

import binascii
import os
import random
import struct
import time
from collections.abc import Callable

import numpy as np
import serial
from hil_support import Hil

from runtime.protocol import Arm, Decoder, Encoder, Fault, Hello, Motors, RigState, Status

StartHil = Callable[..., Hil]
SECONDS = float(os.environ.get("QUADTUNE_FUZZ_SECONDS", "6"))
BYTES_PER_TICK = 230  # 230400 baud, 10 bits a byte, 10 ms
MOTORS = ("m1", "m2", "m3", "m4")


def crc_frame(type_id: int, payload: bytes, seq: int) -> bytes:
    body = struct.pack("<BHB", type_id, seq, len(payload)) + payload
    return b"\xa5\x5a" + body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def garbage(rng: random.Random, n: int, *, allow_valid: bool) -> bytes:
    """``n`` bytes of bad input: every kind the issue names, mixed."""
    out = bytearray()
    while len(out) < n:
        kind = rng.randrange(6)
        if kind == 0:
            out += rng.randbytes(rng.randrange(1, 80))  # random bytes
        elif kind == 1:  # a truncated frame
            frame = crc_frame(rng.choice((2, 3, 4, 5, 7)), rng.randbytes(rng.choice((0, 4, 16))), rng.randrange(65536))
            out += frame[: rng.randrange(1, len(frame))]
        elif kind == 2:  # a length byte above 64, then whatever
            out += b"\xa5\x5a" + bytes([rng.randrange(256), 0, 0, rng.randrange(65, 256)]) + rng.randbytes(rng.randrange(80))
        elif kind == 3:  # a run of sync bytes
            out += b"\xa5\x5a" * rng.randrange(1, 20) + b"\xa5" * rng.randrange(5)
        elif kind == 4 and allow_valid:  # a valid CRC on a length wrong for the type (never a MOTORS of 16 bytes)
            type_id, length = rng.choice(((2, 15), (2, 17), (3, 1), (4, 2), (5, 3), (7, 5), (0x42, 8)))
            out += crc_frame(type_id, rng.randbytes(length), rng.randrange(65536))
        else:  # a frame with one bit flipped
            frame = bytearray(crc_frame(rng.choice((2, 3, 4)), rng.randbytes(rng.choice((0, 16))), rng.randrange(65536)))
            frame[rng.randrange(2, len(frame))] ^= 1 << rng.randrange(8)
            out += frame
    return bytes(out[:n])


def answers_hello(port: serial.Serial, tx: Encoder) -> Hello:
    decoder = Decoder()
    port.reset_input_buffer()
    port.write(tx.encode(Hello()))
    give_up = time.monotonic() + 10.0  # a deadline for the answer, not a timing: a loaded machine answers late
    while time.monotonic() < give_up:
        for m in decoder.feed(port.read(4096)):
            if isinstance(m, Hello) and not m.request:
                return m
        time.sleep(0.01)
    raise AssertionError("the rig did not answer HELLO after the fuzzing")


def test_garbage_at_line_rate_never_arms_or_moves_a_disarmed_rig(start_hil: StartHil) -> None:
    hil = start_hil()
    rng = random.Random(12)
    with serial.Serial(hil.path, timeout=0) as port:
        end = time.monotonic() + SECONDS
        while time.monotonic() < end:
            port.write(garbage(rng, BYTES_PER_TICK, allow_valid=True))
            port.read(4096)  # keep the rig's output flowing, as the PC would
            time.sleep(0.01)
        assert hil.proc.poll() is None, "the firmware build exited"
        hello = answers_hello(port, Encoder())
    rows = hil.rows()
    assert hello.version == 2 and hello.state == RigState.DISARMED
    assert np.all(rows["state"] == RigState.DISARMED) and all(np.all(rows[m] == 0.0) for m in MOTORS)
    assert rows["rx_crc_errors"][-1] > 0 and rows["t"][-1] >= SECONDS - 0.5  # it was fed, and ticked all along


def test_garbage_between_commands_never_changes_what_an_armed_rig_drives(start_hil: StartHil) -> None:
    hil = start_hil("--watchdog-ms", "500")
    rng = random.Random(13)
    tx = Encoder()
    with serial.Serial(hil.path, timeout=0) as port:
        decoder = Decoder()
        port.write(tx.encode(Arm()))
        end = time.monotonic() + SECONDS
        while time.monotonic() < end:
            # no valid-CRC frame in the garbage: every frame the rig may act on is a MOTORS (42, 42, 42, 42)
            port.write(garbage(rng, BYTES_PER_TICK - 24, allow_valid=False) + tx.encode(Motors((42.0, 42.0, 42.0, 42.0))))
            decoder.feed(port.read(4096))
            time.sleep(0.01)
        time.sleep(1.0)  # the commands stop: watchdog, idle, off
        assert hil.proc.poll() is None
        statuses = [m for m in decoder.feed(port.read(65536)) if isinstance(m, Status)]
    rows = hil.rows()
    armed = rows["state"] == RigState.ARMED
    assert armed.sum() > 0.8 * SECONDS * 100  # armed nearly throughout (a lost ARM would leave it disarmed)
    for m in MOTORS:
        assert set(np.unique(rows[m][armed])) <= {0.0, 42.0}  # nothing but the command, or 0 before the first
    failsafe = np.nonzero(rows["state"] == RigState.FAILSAFE)[0]
    assert failsafe.size and rows["fault"][failsafe[0]] == Fault.WATCHDOG
    assert all(rows[m][failsafe[0]] == 10.0 and rows[m][-1] == 0.0 for m in MOTORS)  # idle at once, then off
    assert statuses  # the rig kept reporting through it
