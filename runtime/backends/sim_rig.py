"""SimRig: the rig's side of the protocol played in-process on the nonlinear simulator, in lock-step.

Time advances only when the loop sleeps (:class:`runtime.clock.LockstepClock`): the simulator then
steps whole sample periods, holding the motor commands over each (zero-order hold), and takes an
IMU sample at the end of each. The rig's computational delay (``rig.delay`` samples) is a queue of
commands, exactly as the tuner's evaluator models it: the command sent after the sample of tick
``k`` drives the motors from tick ``k + delay`` to ``k + delay + 1``. The simulator's parameters
(:func:`plant.simulator.sim_params`) make its small-angle linearisation the rig's nominal model of
each axis (for the paper's rig the identified Eq. 15 on pitch and roll, Eq. 20 on yaw, with the
actuators of Eq. 22-23). So, noise off, the loop on a SimRig is the evaluator's nominal scenario
plus the nonlinear terms (``sin``, coupling, per-motor saturation) and the complementary filter.

This is the one runtime module that imports :mod:`plant`.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from plant.rig import Rig
from plant.sim_kernel import advance
from plant.simulator import ImuNoise, SimParams, attitude, imu, rest_state, sim_params
from runtime.backends import Command, Reading
from runtime.clock import LockstepClock
from runtime.mixer import HOVER_PWM, Motors4
from runtime.protocol import Arm, Disarm, Fault, Motors, RigState, Sensor, Status

__all__ = ["SimRig"]

_OFF: Motors4 = (0.0, 0.0, 0.0, 0.0)


class SimRig:
    """A simulated rig behind the :class:`runtime.backends.Backend` interface.

    Parameters
    ----------
    rig : the rig whose nominal models, actuators, sample time and delay are simulated
    clock : the lock-step clock the loop runs on
    params : simulator parameters; default :func:`plant.simulator.sim_params` of ``rig``
    noise : IMU noise, or None for exact readings
    seed : seed of the noise generator
    send_attitude : also send the true attitude as the rig's own estimate (logged for comparison)
    """

    def __init__(
        self,
        rig: Rig,
        clock: LockstepClock,
        *,
        params: SimParams | None = None,
        noise: ImuNoise | None = None,
        seed: int = 0,
        send_attitude: bool = False,
    ) -> None:
        self.params = params if params is not None else sim_params(rig, hover=HOVER_PWM)
        self.sample_time = rig.sample_time
        self._clock = clock
        self._noise = noise
        self._rng = np.random.default_rng(seed)
        self._send_attitude = send_attitude
        self.state = rest_state(self.params)
        self._start = clock.now()
        self._time = self._start
        self._ticks = 0
        self._queue: deque[Motors4] = deque([_OFF] * rig.delay)
        self._latest: Motors4 = _OFF
        self._rig_state = RigState.DISARMED
        self._sample: Sensor | None = None
        self._fault = Fault.BOOT
        self._status: Status | None = Status(RigState.DISARMED, self._fault)

    def open(self) -> None:
        """Start the simulated rig at rest, motors off, and take its first sample."""
        self._clock.on_advance(self._advance_to)
        self._sample = self._measure()

    def read(self) -> Reading:
        """The newest sample and status since the last call."""
        out = Reading((self._sample,) if self._sample is not None else (), self._status)
        self._sample, self._status = None, None
        return out

    def send(self, command: Command) -> None:
        """Act on a message as the rig firmware does (docs/protocol.md §7)."""
        if isinstance(command, Arm):
            if self._rig_state == RigState.DISARMED:
                self._rig_state, self._fault = RigState.ARMED, Fault.NONE
            self._status = Status(self._rig_state, self._fault)
        elif isinstance(command, Disarm):
            self._rig_state, self._fault = RigState.DISARMED, Fault.NONE
            self._latest = _OFF
            self._status = Status(self._rig_state, self._fault)
        elif isinstance(command, Motors) and self._rig_state == RigState.ARMED:
            self._latest = command.commands

    def close(self) -> None:
        """Nothing to release."""

    def _advance_to(self, t: float) -> None:
        while self._time + 0.5 * self.sample_time <= t:
            self._queue.append(self._latest)
            applied = self._queue.popleft()
            # the simulator's step compiled (plant.sim_kernel: plant.simulator.advance's result, to 1e-9)
            self.state = advance(self.state, np.asarray(applied), self.params, self.sample_time)
            self._ticks += 1
            self._time = self._start + self._ticks * self.sample_time
            self._sample = self._measure()
            if self._ticks % 10 == 0 and self._status is None:  # at least every 100 ms (docs/protocol.md §4.5)
                self._status = Status(self._rig_state, self._fault)

    def _measure(self) -> Sensor:
        accel, gyro = imu(self.state, self.params, self._noise, self._rng)
        ax, ay, az = (float(v) for v in accel)
        gx, gy, gz = (float(v) for v in gyro)
        truth = None
        if self._send_attitude:
            roll, pitch, yaw = (float(v) for v in attitude(self.state))
            truth = (roll, pitch, yaw)
        stamp = round(self._time * 1e6) % (1 << 32)
        return Sensor(stamp, (ax, ay, az), (gx, gy, gz), truth)
