"""Which messages the SITL streams before anyone asks, and how often (sim time, Hz).

``telemetry_rates`` (a scenario key) chooses the table:

* ``sitl`` (the default): the SITL's one table for both flavours. The lockstep flights, the
  campaigns and the paper experiments were measured on it, so it stays the default;
* ``flavour``: what each autopilot's own link sends by default, restricted to the messages
  this SITL builds (sources in sim/sitl/CONTRACT.md, "Message rates"). PX4: its onboard link
  (``mavlink start -m onboard``, the mode of PX4 SITL's offboard-API port 14540):
  ``src/modules/mavlink/mavlink_main.cpp`` ``streams_mode_onboard``, applied by
  ``Mavlink::configure_streams_to_default``. ArduCopter: every SRx_ stream rate defaults to 0
  (``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp``, the ``APM_BUILD_COPTER_OR_HELI``
  ``AP_MAV_DEFAULT_STREAM_RATE_*``): nothing but the heartbeat until a client asks
  (REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL).

In both tables the odour (NAMED_VALUE_FLOAT "ODOR") comes at the sensor's own
``sensors.odour_rate_hz`` (a companion sensor pushed through the autopilot, not one of its
streams); in ``sitl`` the wind message at ``sensors.wind_rate_hz``.
"""

from __future__ import annotations

TELEMETRY_RATES = ("sitl", "flavour")

# The SITL's own table (both flavours); the wind message and the odour are the scenario's.
SITL_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 20.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 2.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 1.0,
}

# PX4 streams_mode_onboard, for the messages built here. GPS_RAW_INT is unlimited_rate there:
# sent on every sensor_gps sample, which PX4 SITL's SensorGpsSim::init schedules at 125 ms
# (src/modules/simulation/sensor_gps_sim/SensorGpsSim.cpp, 8 Hz). HEARTBEAT: 1 Hz in every mode
# (Mavlink::task_main: configure_stream("HEARTBEAT", 1.0f), "rate never adjusted").
PX4_ONBOARD_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "ATTITUDE": 100.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 50.0,
    "GPS_RAW_INT": 8.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "WIND_COV": 10.0,
    "GPS_GLOBAL_ORIGIN": 1.0,  # sent on a change only (GPS_GLOBAL_ORIGIN.hpp)
}

# ArduCopter: SRx_ all 0; the heartbeat is sent by the vehicle's 1 Hz scheduler task.
ARDUCOPTER_RATES_HZ = {"HEARTBEAT": 1.0}


def default_rates_hz(
    telemetry_rates: str, px4: bool, wind_rate_hz: float, odour_rate_hz: float
) -> dict[str, float]:
    """The streams sent from boot (name -> Hz) for a flavour (``px4`` or ArduCopter)."""
    if telemetry_rates not in TELEMETRY_RATES:
        raise ValueError(
            f"telemetry_rates: must be one of {', '.join(TELEMETRY_RATES)}, got {telemetry_rates!r}"
        )
    if telemetry_rates == "sitl":
        rates = dict(SITL_RATES_HZ)
        rates["WIND_COV" if px4 else "WIND"] = wind_rate_hz
        if px4:  # PX4's own link streams it (on a change: one after the fix, one per move)
            rates["GPS_GLOBAL_ORIGIN"] = PX4_ONBOARD_RATES_HZ["GPS_GLOBAL_ORIGIN"]
    else:
        rates = dict(PX4_ONBOARD_RATES_HZ if px4 else ARDUCOPTER_RATES_HZ)
    rates["ODOR"] = odour_rate_hz
    return rates


def streams_from_boot(telemetry_rates: str, px4: bool) -> bool:
    """Whether a stream added later (the mission protocol's MISSION_CURRENT) is sent by
    default: not on ArduCopter with its own rates (MISSION_CURRENT is in SRx_EXT_STAT)."""
    return telemetry_rates == "sitl" or px4
