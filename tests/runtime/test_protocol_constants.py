"""docs/protocol.md §7 lists every constant the PC uses; this checks each value against the code that uses it."""

from __future__ import annotations

import inspect
import math
import re
from pathlib import Path

from runtime.backends import serial_rig
from runtime.backends.serial_rig import SerialRig
from runtime.loop import LoopConfig
from runtime.mixer import HOVER_PWM
from runtime.protocol import Decoder
from runtime.rig_constants import MAX_RIG_WATCHDOG, MAX_STATUS_PERIOD, STATUS_PERIODS
from runtime.runaway import HOLD, MARGIN
from runtime.safety import SEQUENCE_RESETS, SafetyLimits
from runtime.spin_check import MIN_GAIN, PULSE, QUIET, UNSTABLE_BOUND, UNSTABLE_HOLD, UNSTABLE_PULSE
from runtime.stamps import RATE_BOUNDS, WINDOW
from tuner.deploy.session import MAX_SILENCE, deploy

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"


def _table() -> dict[str, str]:
    text = DOC.read_text()
    block = text.split("<!-- pc-constants: begin -->")[1].split("<!-- pc-constants: end -->")[0]
    rows = [line.split("|")[1:-1] for line in block.strip().splitlines()[2:]]
    return {name.strip(): f"{value.strip()} | {meaning.strip()}" for name, value, meaning in rows}


def _default(function: object, name: str) -> object:
    return inspect.signature(function).parameters[name].default  # type: ignore[arg-type]


def test_the_docs_table_of_the_pcs_constants_matches_the_code() -> None:
    limits, config = SafetyLimits(), LoopConfig()
    link = f"more than {limits.link_errors} in {limits.link_window:g} s"
    expected = {
        "HELLO wait": f"{serial_rig.HELLO_WAIT:g} s",
        "HELLO retry": f"{serial_rig.HELLO_RETRY:g} s",
        "connect wait": f"{serial_rig.CONNECT_WAIT:g} s",
        "sensor silence": f"{limits.silence * 1e3:g} ms",
        "STATUS timeout": f"{limits.status_silence:g} s",
        "connect timeout": f"{config.connect_timeout:g} s",
        "preflight": f"{config.preflight:g} s",
        "ARM acknowledgement": f"{config.arm_timeout:g} s",
        "ramp": f"{config.ramp:g} s",
        "DISARM acknowledgement": f"{config.disarm_timeout:g} s",
        "CRC failures": link,
        "dropped frames": link,
        "time stamps": f"{RATE_BOUNDS[0]:g}..{RATE_BOUNDS[1]:g} periods",
        "idle": f"{limits.idle:g} PWM",
        "rig watchdog": f"{limits.rig_watchdog * 1e3:g} ms",
        "yaw-rate ceiling": f"{math.degrees(limits.yaw_rate_ceiling):g} °/s",
        "runaway margin": f"{math.degrees(MARGIN['pitch']):g}°, {math.degrees(MARGIN['yaw']):g} °/s",
        "runaway hold": f"{HOLD:g} s",
        "spin check": f"{PULSE:g} s, {PULSE:g} s, {QUIET:g} s",
        "unstable spin check": f"{UNSTABLE_PULSE:g} s, {UNSTABLE_PULSE:g} s, {UNSTABLE_BOUND:g}°",
        "envelope": f"±{math.degrees(limits.envelope):g}°",
        "full scale": f"{math.degrees(limits.max_rate):g} °/s, {limits.max_accel / 9.81:g} g",
        "unsent backlog": f"{_default(SerialRig, 'backlog') / 1024:g} KiB",
        "baud": f"{_default(deploy, 'baudrate')}",
    }
    table = _table()
    assert set(table) == set(expected), set(table) ^ set(expected)
    for name, value in expected.items():
        assert table[name].startswith(value + " |"), (name, table[name], value)
    # the numbers the meanings quote
    assert f"at most {MAX_SILENCE:g} s" in table["sensor silence"]
    assert f"{serial_rig.HELLO_BACKSTOP:g} s of the PC's" in table["HELLO wait"]
    assert f"({HOVER_PWM:g} PWM)" in table["ramp"]
    assert re.search(rf"above {Decoder().max_gap}\b", table["dropped frames"])
    assert f"more than {SEQUENCE_RESETS} in a run" in table["dropped frames"] and f"last {WINDOW} samples" in table["time stamps"]
    assert _default(SerialRig, "baudrate") == _default(deploy, "baudrate")
    assert MARGIN["pitch"] == MARGIN["roll"]
    assert f"{2e3 * config.sample_time:g}..{MAX_RIG_WATCHDOG * 1e3:g} ms" in table["rig watchdog"]
    assert f"{STATUS_PERIODS} of the periods" in table["STATUS timeout"]
    assert limits.status_silence == STATUS_PERIODS * 0.1 and MAX_STATUS_PERIOD * 1e3 == 200  # the prose: 10..200 ms
    assert f"holds it {UNSTABLE_HOLD:g} s" in table["unstable spin check"]
    assert f"0..{HOVER_PWM:g} PWM" in table["idle"] and f"below {MIN_GAIN:g} times" in table["spin check"]
