"""The firmware on the Cortex-M3 under QEMU (issue 21): which tools are here, how a semihosted image is run."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from hil_support import BUILD, ROOT

from runtime.realtime import PRIORITY
from support import exclusive

M3_BUILD = BUILD / "m3"
NEWLIB = Path("/usr/lib/arm-none-eabi/newlib")
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-g++", "arm-none-eabi-size", "qemu-system-arm")
PACKAGES = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"


def missing() -> list[str]:
    """The tools (and newlib) the Cortex-M3 tests need and this machine lacks."""
    absent = [t for t in TOOLS if shutil.which(t) is None]
    return [*absent, *([] if NEWLIB.is_dir() else ["newlib"])]


needs_m3 = pytest.mark.skipif(bool(missing()), reason=f"{' '.join(missing())} not found (apt-get install {PACKAGES})")


def build(*targets: str) -> None:
    """``make`` the given files (paths relative to the repository), one pytest-xdist worker at a time."""
    with exclusive(BUILD.parent / ".build.lock"):
        proc = subprocess.run(["make", "-s", *targets], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def qemu_command(elf: Path, *args: str, icount: bool = False, serial: str = "null") -> list[str]:
    """qemu-system-arm on mps2-an385 (Cortex-M3) with semihosting; ``args`` are the program's argv after its name."""
    config = ",".join(["enable=on", "target=native", f"arg={elf.stem}", *(f"arg={a}" for a in args)])
    return ["qemu-system-arm", "-M", "mps2-an385", "-display", "none", "-monitor", "none", "-serial", serial,
            *(["-icount", "shift=0"] if icount else []), "-semihosting-config", config, "-kernel", str(elf)]  # fmt: skip


def run_m3(elf: Path, *args: str, icount: bool = False, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run a semihosted image to its exit (its status is the program's: SYS_EXIT_EXTENDED)."""
    return subprocess.run(qemu_command(elf, *args, icount=icount), capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)  # fmt: skip


def rig_priority() -> None:
    """``preexec_fn`` of QEMU running a rig image: ``SCHED_FIFO`` one below the PC's loop where permitted (as the
    virtual rig takes, runtime/realtime.py), else ``nice -10``. The guest sleeps in WFI between interrupts, so
    QEMU takes little of a core; under load at normal priority it is the one that waits (issue 21's study)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY - 1))
    except OSError:
        with contextlib.suppress(OSError):
            os.nice(-10)
