"""MAV_CMD_PREFLIGHT_CALIBRATION: the answer each flavour gives and, for the calibrations a
vehicle standing still on the ground can complete, the STATUSTEXT progress it prints.

PX4 (Commander.cpp ``handle_command`` VEHICLE_CMD_PREFLIGHT_CALIBRATION): armed or a
calibration already running -> TEMPORARILY_REJECTED; the gyro (param1 1) and level (param5 2)
calibrations run here, in sim time, with the QGroundControl strings of
``calibration_messages.h`` as ``gyro_calibration.cpp`` and ``level_calibration.cpp`` print
them. ArduPilot (GCS_Common.cpp ``handle_command_preflight_calibration``): armed -> "Disarm
to allow calibration", FAILED; gyro (param1 1) and barometer (param3 1) answer at once.
Sources and what is not modelled: sim/sitl/CONTRACT.md "Preflight calibration".
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
INFO = mavlink.MAV_SEVERITY_INFO

# calibration_messages.h (the "2" is the calibration protocol version QGroundControl reads).
CAL_STARTED = "[cal] calibration started: 2 {}"
CAL_DONE = "[cal] calibration done: {}"
CAL_PROGRESS = "[cal] progress <{}>"
# The simulated gyro's and attitude's publication rate (the SITL has no IMU; PX4 SITL's
# simulated IMU publishes at a few hundred Hz).
IMU_RATE_HZ = 250.0
GYRO_SAMPLES = 250  # gyro_calibration.cpp CALIBRATION_COUNT
LEVEL_DURATION_S = 0.5  # level_calibration.cpp calibration_duration
PROPAGATE_S = 0.6  # both: px4_usleep(600000) after the done message
# ArduPilot MAV_CMD_PREFLIGHT_CALIBRATION param5 force-save value (PREFLIGHT_CALIBRATION_*_FORCE_SAVE).
FORCE_SAVE = 76


class Calibration:
    def __init__(self, flavour: str, out, clock, state) -> None:
        self.px4 = flavour == "px4"
        self.out = out
        self.clock = clock
        self.s = state
        self._texts: list[tuple[int, str]] = []  # (t_us, text) still to print
        self._busy_until_us = 0

    @property
    def busy(self) -> bool:
        return self.clock.t_us < self._busy_until_us

    def command(self, p: tuple) -> int:
        """The MAV_RESULT of a PREFLIGHT_CALIBRATION with params ``p`` (param1..param7)."""
        v = [round(x) if x == x and abs(x) < 1e6 else -1 for x in p]  # NaN/inf match nothing
        return self._px4(v) if self.px4 else self._ardupilot(p, v)

    def _px4(self, v: list[int]) -> int:
        if self.s.armed or self.busy:
            return TEMP_REJECTED  # "reject if armed or shutting down" (worker busy)
        if v[0] == 1:
            self._gyro()
            return ACCEPTED
        if 3 in (v[0], v[4], v[6]):
            return UNSUPPORTED  # temperature calibration: the events module's (not modelled)
        # mag, baro, RC, RC trim, accel, accel quick, airspeed, ESC: PX4 accepts and runs
        # them; they are not modelled here (most need the vehicle turned by hand).
        if v[1] == 1 or v[2] == 1 or v[3] in (1, 2) or v[4] in (1, 4) or v[5] in (1, 2) or v[6] == 1:
            return UNSUPPORTED
        if v[4] == 2:
            self._level()
            return ACCEPTED
        if v[3] == 0:
            return ACCEPTED  # "RC calibration ended": nothing to restore here
        return UNSUPPORTED

    def _gyro(self) -> None:
        """gyro_calibration.cpp: started; progress every CALIBRATION_COUNT/20 samples as
        (count x 100) / CALIBRATION_COUNT; done once the samples are in (no motion on the
        ground: the offsets pass the median check at the first try)."""
        t0 = self.clock.t_us
        dt = 1e6 / IMU_RATE_HZ
        texts = [(t0, CAL_STARTED.format("gyro"))]
        step = GYRO_SAMPLES // 20
        for n in range(step, GYRO_SAMPLES, step):
            texts.append((t0 + int(n * dt), CAL_PROGRESS.format(n * 100 // GYRO_SAMPLES)))
        end = t0 + int(GYRO_SAMPLES * dt)
        texts.append((end, CAL_DONE.format("gyro")))
        self._schedule(texts, end + int(PROPAGATE_S * 1e6))

    def _level(self) -> None:
        """level_calibration.cpp: started; attitude samples for 500 ms, progress reported each
        time it passes the last report by 20; progress <100>; done (level on the ground: no
        motion, no excess angle)."""
        t0 = self.clock.t_us
        dt = 1e6 / IMU_RATE_HZ
        texts = [(t0, CAL_STARTED.format("level"))]
        last = -100
        t = 0.0
        while t < LEVEL_DURATION_S * 1e6:
            progress = int(100 * t / (LEVEL_DURATION_S * 1e6))
            if progress >= last + 20:
                texts.append((t0 + int(t), CAL_PROGRESS.format(progress)))
                last = progress
            t += dt
        end = t0 + int(LEVEL_DURATION_S * 1e6)
        texts += [(end, CAL_PROGRESS.format(100)), (end, CAL_DONE.format("level"))]
        self._schedule(texts, end + int(PROPAGATE_S * 1e6))

    def _schedule(self, texts: list[tuple[int, str]], busy_until_us: int) -> None:
        self._texts = texts
        self._busy_until_us = busy_until_us
        self.out.event("calibration_started", texts=len(texts))
        self.tick()

    def _ardupilot(self, p: tuple, v: list[int]) -> int:
        if self.s.armed:
            self.out.statustext(mavlink.MAV_SEVERITY_NOTICE, "Disarm to allow calibration")
            return FAILED
        if v[0] == 1:
            return ACCEPTED  # AP::ins().calibrate_gyros() on a vehicle at rest
        if v[2] == 1:
            self.out.statustext(INFO, "Updating barometer calibration")
            self.out.statustext(INFO, "Barometer calibration complete")
            return ACCEPTED  # no airspeed sensor: no IN_PROGRESS airspeed calibration
        if v[4] == FORCE_SAVE or v[1] == FORCE_SAVE:
            return ACCEPTED  # force-save of an existing accel / compass calibration
        # Full, trim and simple accel calibrations (param5 1, 2, 4) and Copter's compassmot
        # (param6 1) are not modelled; everything else is ArduPilot's own UNSUPPORTED.
        return UNSUPPORTED

    def tick(self) -> None:
        now = self.clock.t_us
        while self._texts and self._texts[0][0] <= now:
            self.out.statustext(INFO, self._texts.pop(0)[1])
