"""Interoperability: MAVSDK (the 4.x native binding) calibrates the gyro, injects failures
and takes manual control of the SITL's PX4 flavour as it would of PX4: its calibration
plugin parses the SITL's [cal] texts, its failure plugin gets PX4's answers, its manual
control plugin's stick stream makes POSCTL available."""

from __future__ import annotations

import math
import threading

import pytest
from mavsdk.plugins.action import Action
from mavsdk.plugins.calibration import Calibration, CalibrationResult
from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit
from mavsdk.plugins.manual_control import ManualControl, ManualControlError
from mavsdk.plugins.offboard import Attitude, Offboard
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from mavsdk_util import healthy, mavsdk_sitl


def test_mavsdk_gyro_calibration_failure_injection_and_manual_control_on_px4(tmp_path):
    with mavsdk_sitl(tmp_path, "--autopilot", "px4", "--speed", "2", "--seed", "5") as system:
        # Calibration: MAVSDK turns the [cal] texts into progress and the final result.
        got: list[tuple[CalibrationResult, float]] = []
        done = threading.Event()

        def on_cal(result, data, _ud):
            got.append((result, data.progress if data.has_progress else float("nan")))
            if result != CalibrationResult.NEXT:
                done.set()

        Calibration(system).calibrate_gyro_async(on_cal)
        assert done.wait(30), f"no calibration result (got {got})"
        assert got[-1][0] == CalibrationResult.SUCCESS, got
        progress = [p for r, p in got if r == CalibrationResult.NEXT and p == p]
        assert len(progress) >= 10 and progress == sorted(progress)

        # Failure injection: GPS, baro and battery off/ok accepted, the RC signal (no PX4
        # module acts on it) unsupported, and refused once SYS_FAILURE_EN is 0.
        fail = Failure(system)
        for unit in (FailureUnit.SENSOR_GPS, FailureUnit.SENSOR_BARO, FailureUnit.SYSTEM_BATTERY):
            assert fail.inject(unit, FailureType.OFF, 0) == FailureResult.SUCCESS
            assert fail.inject(unit, FailureType.OK, 0) == FailureResult.SUCCESS
        with pytest.raises(FailureError) as e:
            fail.inject(FailureUnit.SYSTEM_RC_SIGNAL, FailureType.OFF, 0)
        assert e.value.result == FailureResult.UNSUPPORTED
        Param(system).set_param_int("SYS_FAILURE_EN", 0)
        with pytest.raises(FailureError) as e:
            fail.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        assert e.value.result == FailureResult.DENIED

        # Manual control: POSCTL is refused without a stick, accepted while one streams.
        mc = ManualControl(system)
        with pytest.raises(ManualControlError):
            mc.start_position_control()
        stop = threading.Event()

        def stick() -> None:
            while not stop.is_set():
                mc.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
                stop.wait(0.05)

        t = threading.Thread(target=stick, daemon=True)
        t.start()
        try:
            stop.wait(1.0)
            mc.start_position_control()
        finally:
            stop.set()
            t.join(5)


def test_mavsdk_offboard_attitude_tilts_the_px4_flavour_forward(tmp_path):
    with mavsdk_sitl(tmp_path, "--autopilot", "px4", "--speed", "3", "--seed", "6") as system:
        tel, act, off = Telemetry(system), Action(system), Offboard(system)
        pv, mode = healthy(tel, "position_velocity_ned", "flight_mode")
        act.set_takeoff_altitude(2.0)
        act.arm()
        act.takeoff()
        mode.wait(lambda v: v == FlightMode.HOLD and -pv.value.position.down_m > 1.9, 30, "Hold at 2 m")
        yaw_deg = tel.heading().heading_deg
        tilt_deg = 5.0
        hover = 0.5 / math.cos(math.radians(tilt_deg))  # MPC_THR_HOVER 0.5, tilted
        off.set_attitude(Attitude(0.0, 0.0, yaw_deg, 0.5))
        off.start()  # an attitude target is the offboard signal
        mode.wait(lambda v: v == FlightMode.OFFBOARD, 10, "OFFBOARD")
        off.set_attitude(Attitude(0.0, -tilt_deg, yaw_deg, hover))  # nose down: forward
        yaw = math.radians(yaw_deg)

        def ahead(v) -> float:
            return v.velocity.north_m_s * math.cos(yaw) + v.velocity.east_m_s * math.sin(yaw)

        p = pv.wait(lambda v: ahead(v) > 1.5, 20, "1.5 m/s forward")
        # Thrust is open loop here (no altitude hold in attitude control): the height drifts
        # with the wall-clock time between the targets in --speed mode, a little more when the
        # machine is loaded (2.15 m seen). It neither climbed away nor fell.
        assert -p.position.down_m == pytest.approx(2.0, abs=0.4)
        off.set_attitude(Attitude(0.0, 0.0, yaw_deg, 0.5))
        off.stop()
        mode.wait(lambda v: v == FlightMode.HOLD, 10, "Hold after offboard stop")
