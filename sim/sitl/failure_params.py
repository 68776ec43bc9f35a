"""The parameters the failure rules read, at the flavour's defaults, ranges and types (rows as
sim.sitl.params takes them: default, min, max, SI attribute, scale, MAV_PARAM_TYPE).

PX4 ``commander_params.c``: PARAM_DEFINE_INT32(COM_LOW_BAT_ACT, 0) (0 Warning, 2 Land, 3 Return
at critical / land at emergency; ``Failsafe::fromBatteryWarningActParam`` also maps 1 to
Return). ArduPilot: ``libraries/SITL/SITL.cpp`` SIM_BATT_VOLTAGE (AP_Float, 12.6 V),
SIM_RC_FAIL (AP_Int8, 0 none, 1 no pulses, 2 throttle 950 us); ``libraries/AP_BattMonitor/
AP_BattMonitor_Params.cpp`` BATT_LOW_VOLT (10.5 V for Copter, DEFAULT_LOW_BATTERY_VOLTAGE),
BATT_CRT_VOLT (0: off), BATT_LOW_TIMER (10 s, 0..120), BATT_FS_LOW_ACT / BATT_FS_CRT_ACT (0
None .. 6); their integer types (AP_Int8) are AP_BattMonitor_Params.h's, not read here.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_I8, _I32 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT32

PX4_FAILURE_PARAMS: dict[str, tuple] = {
    "COM_LOW_BAT_ACT": (0, 0, 3, None, 1.0, _I32),
}
ARDUPILOT_FAILURE_PARAMS: dict[str, tuple] = {
    "SIM_BATT_VOLTAGE": (12.6, 0.0, 100.0),
    "SIM_RC_FAIL": (0, 0, 2, None, 1.0, _I8),
    "BATT_LOW_VOLT": (10.5, 0.0, 100.0),
    "BATT_CRT_VOLT": (0.0, 0.0, 100.0),
    "BATT_LOW_TIMER": (10, 0, 120, None, 1.0, _I8),
    "BATT_FS_LOW_ACT": (0, 0, 7, None, 1.0, _I8),
    "BATT_FS_CRT_ACT": (0, 0, 7, None, 1.0, _I8),
}
