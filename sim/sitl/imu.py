"""HIGHRES_IMU, built from the vehicle's kinematic state: not streamed by default, sent at the
rate a client asks for (SET_MESSAGE_INTERVAL) or once (REQUEST_MESSAGE), as PX4's
``MavlinkStreamHighresIMU`` (streams/HIGHRES_IMU.hpp) fills it: specific force and body
rates in FRD, the magnetic field in gauss, the barometer's pressure in Pa (PX4 sends
``baro_pressure_pa`` in the field MAVLink documents in hPa), its altitude and temperature.
The vehicle model is level-flying (sim.sitl.kinematics), so body axes are the heading's.
"""

from __future__ import annotations

import math

from sim.sitl.kinematics import GRAVITY_M_S2

# The geomagnetic field near the default home (WMM 2025 at 47.4 N 8.5 E, rounded): north
# 0.216 G, east 0.008 G, down 0.423 G. Only its direction matters to a client's heading.
MAG_NED_GAUSS = (0.216, 0.008, 0.423)
# The ISA troposphere (ICAO Doc 7488): sea-level pressure and temperature, lapse rate.
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = 5.25588
# HIGHRES_IMU_UPDATED_FLAGS: accel, gyro, mag, abs pressure, pressure alt, temperature;
# no differential pressure (bit 10): the SITL's vehicle has no airspeed sensor.
FIELDS_UPDATED = 0x1FFF & ~(1 << 10)


def isa_pressure_pa(alt_amsl_m: float) -> float:
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_amsl_m / ISA_T0_K) ** ISA_EXPONENT


def highres_imu(mav, t_us: int, acc_ned_m_s2, yaw_rad: float, yaw_rate_rad_s: float, alt_amsl_m: float):
    """HIGHRES_IMU for a level vehicle with heading ``yaw_rad`` and NED acceleration
    ``acc_ned_m_s2`` at ``alt_amsl_m`` (``mav`` the link's MAVLink encoder)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    fn, fe, fd = acc_ned_m_s2[0], acc_ned_m_s2[1], acc_ned_m_s2[2] - GRAVITY_M_S2
    mn, me, md = MAG_NED_GAUSS
    temp_c = ISA_T0_K - ISA_LAPSE_K_M * alt_amsl_m - 273.15
    return mav.highres_imu_encode(
        t_us,
        fn * c + fe * s,
        -fn * s + fe * c,
        fd,
        0.0,
        0.0,
        yaw_rate_rad_s,
        mn * c + me * s,
        -mn * s + me * c,
        md,
        isa_pressure_pa(alt_amsl_m),
        0.0,
        alt_amsl_m,
        temp_c,
        FIELDS_UPDATED,
    )
