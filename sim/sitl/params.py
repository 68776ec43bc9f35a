"""Autopilot parameters (the PARAM protocol), with their ranges and SI meaning.

Names and units are the flavour's own (PX4: SI; ArduPilot: cm, cm/s, cdeg), so clients can
use what they already know. Each is sent with the type the flavour declares it with
(``mav_type``: PX4's PARAM_DEFINE_INT32 as INT32, ArduPilot's AP_Int8/16/32 as INT8/16/32,
floats as REAL32) and in the flavour's encoding of an integer in PARAM_VALUE's float field:
PX4 copies the int32's bytes (PARAM_ENCODE_BYTEWISE), ArduPilot casts the value to float
(PARAM_ENCODE_C_CAST). A PARAM_SET is decoded the same way: PX4 ignores one whose type is not
the parameter's, ArduPilot takes any type and truncates (value + 0.01 toward zero) into the
integer's range. Parameters that no model here reads (``stored``) are kept and echoed so a
ground station's download looks like the flavour's. The kinematics read the SI attributes
(``max_speed_m_s`` ...), recomputed whenever a parameter is set; the multicopter model's
controllers (``sim.sitl.poscontrol``) read their gains by name at every update. Those gains
exist only with ``vehicle.model: multicopter``: ``ideal_lag`` has no controller to tune.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sim.sitl.failure_params import ARDUPILOT_FAILURE_PARAMS, PX4_FAILURE_PARAMS
from sim.sitl.modes import PX4
from sim.sitl.scenario import Scenario

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INT_RANGE = {
    MAV_PARAM_TYPE_INT8: (-128, 127),
    MAV_PARAM_TYPE_INT16: (-32768, 32767),
    MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}
I8, I16, I32, F = MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32


@dataclass
class _Spec:
    value: float
    lo: float
    hi: float
    # value * scale = SI quantity named ``attr`` (None: used directly by name).
    attr: str | None = None
    scale: float = 1.0
    mav_type: int = MAV_PARAM_TYPE_REAL32


def int_bits_as_float(value: int) -> float:
    """An int32's bytes read as a float32 (PX4's memcpy into param_value)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def float_bits_as_int(value: float) -> int:
    """A float32's bytes read as an int32 (PX4 decoding PARAM_SET of an INT32)."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


class ParamTable:
    # The SI attributes the kinematics read, set by _derive from the specs' ``attr`` and from
    # ``fixed`` (declared here so their readers are type-checked).
    max_speed_m_s: float
    max_climb_m_s: float
    max_descent_m_s: float
    max_accel_m_s2: float
    takeoff_speed_m_s: float
    land_speed_m_s: float
    rtl_alt_m: float
    max_yaw_rate_deg_s: float
    velocity_tau_s: float
    position_tau_s: float

    def __init__(self, specs: dict[str, _Spec], fixed: dict[str, float], bytewise: bool = False) -> None:
        # bytewise: PX4's integer encoding in the float field; else ArduPilot's C cast.
        self.bytewise = bytewise
        self._specs = specs
        self._names = list(specs)
        self._index = {n: i for i, n in enumerate(self._names)}
        # SI values not exposed as parameters in this flavour.
        self._fixed = fixed
        self._derive()

    def _derive(self) -> None:
        for k, v in self._fixed.items():
            setattr(self, k, v)
        for s in self._specs.values():
            if s.attr is not None:
                setattr(self, s.attr, s.value * s.scale)

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        return self._specs[name].value

    def __len__(self) -> int:
        return len(self._names)

    def names(self) -> list[str]:
        return list(self._names)

    def mav_type(self, name: str) -> int:
        return self._specs[name].mav_type

    def index(self, name: str) -> int:
        return self._index[name]

    def limits(self, name: str) -> tuple[float, float]:
        """The range a PARAM_SET of ``name`` must fall in (its metadata's min and max)."""
        s = self._specs[name]
        return s.lo, s.hi

    def name_at(self, i: int) -> str | None:
        return self._names[i] if 0 <= i < len(self._names) else None

    def wire_value(self, name: str) -> float:
        """The float PARAM_VALUE carries for ``name`` in the flavour's encoding."""
        s = self._specs[name]
        if s.mav_type != MAV_PARAM_TYPE_REAL32 and self.bytewise:
            return int_bits_as_float(int(s.value))
        return float(s.value)

    def set_from_wire(self, name: str, raw: float, mav_type: int) -> tuple[bool, str] | None:
        """Apply a PARAM_SET; None when the flavour ignores it without an answer (PX4: the
        type is not the parameter's)."""
        s = self._specs[name]
        if self.bytewise:
            if mav_type != s.mav_type:
                return None
            if s.mav_type != MAV_PARAM_TYPE_REAL32:
                return self.set(name, float(float_bits_as_int(raw)))
        return self.set(name, raw)

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Set ``name``; refuses non-finite and out-of-range values (state unchanged)."""
        s = self._specs[name]
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            return False, "not a finite number"
        if s.mav_type != MAV_PARAM_TYPE_REAL32:
            # AP_Param::set_float: +-0.01 then the C cast (toward zero), within the type.
            lo, hi = _INT_RANGE[s.mav_type]
            value = float(max(lo, min(hi, math.trunc(value + math.copysign(0.01, value)))))
        if not s.lo <= value <= s.hi:
            return False, f"out of range [{s.lo:g}, {s.hi:g}]"
        s.value = float(value)
        self._derive()
        return True, ""


def build_params(flavour: str, sc: Scenario) -> ParamTable:
    v = sc.vehicle
    fixed = {"velocity_tau_s": v.velocity_tau_s, "position_tau_s": v.position_tau_s}
    if flavour == PX4:
        specs = {
            "MIS_TAKEOFF_ALT": _Spec(v.takeoff_alt_m, 0.3, 120.0),
            "COM_OF_LOSS_T": _Spec(1.0, 0.0, 60.0),
            "COM_DISARM_PRFLT": _Spec(10.0, -1.0, 20.0),
            "COM_DISARM_LAND": _Spec(2.0, -1.0, 20.0),
            "MPC_XY_VEL_MAX": _Spec(v.max_speed_m_s, 0.1, 20.0, "max_speed_m_s"),
            "MPC_Z_VEL_MAX_UP": _Spec(v.max_climb_m_s, 0.1, 8.0, "max_climb_m_s"),
            "MPC_Z_VEL_MAX_DN": _Spec(v.max_descent_m_s, 0.1, 4.0, "max_descent_m_s"),
            "MPC_ACC_HOR": _Spec(v.max_accel_m_s2, 0.1, 15.0, "max_accel_m_s2"),
            "MPC_TKO_SPEED": _Spec(v.takeoff_speed_m_s, 0.1, 5.0, "takeoff_speed_m_s"),
            "MPC_LAND_SPEED": _Spec(v.land_speed_m_s, 0.1, 4.0, "land_speed_m_s"),
            "RTL_RETURN_ALT": _Spec(v.rtl_alt_m, 0.0, 150.0, "rtl_alt_m"),
            "MPC_YAWRAUTO_MAX": _Spec(v.max_yaw_rate_deg_s, 1.0, 360.0, "max_yaw_rate_deg_s"),
        }
    else:
        specs = {
            "GUID_TIMEOUT": _Spec(3.0, 0.1, 5.0),
            "PILOT_TKOFF_ALT": _Spec(v.takeoff_alt_m * 100, 0.0, 1000.0),
            "WPNAV_SPEED": _Spec(v.max_speed_m_s * 100, 20.0, 2000.0, "max_speed_m_s", 0.01),
            "WPNAV_SPEED_UP": _Spec(v.max_climb_m_s * 100, 10.0, 1000.0, "max_climb_m_s", 0.01),
            "WPNAV_SPEED_DN": _Spec(v.max_descent_m_s * 100, 10.0, 500.0, "max_descent_m_s", 0.01),
            "WPNAV_ACCEL": _Spec(v.max_accel_m_s2 * 100, 50.0, 1500.0, "max_accel_m_s2", 0.01),
            "LAND_SPEED": _Spec(round(v.land_speed_m_s * 100), 30.0, 200.0, "land_speed_m_s", 0.01, I16),
            "RTL_ALT": _Spec(round(v.rtl_alt_m * 100), 30.0, 300000.0, "rtl_alt_m", 0.01, I32),
            "DISARM_DELAY": _Spec(10.0, 0.0, 127.0, mav_type=I8),
            # All arming checks on (MAVProxy says "Arming checks disabled" unless it is 1);
            # they cannot be switched off here, so 1 is the only value.
            "ARMING_CHECK": _Spec(1.0, 1.0, 1.0, mav_type=I32),
            "ATC_RATE_Y_MAX": _Spec(v.max_yaw_rate_deg_s, 1.0, 1080.0, "max_yaw_rate_deg_s"),
        }
        fixed["takeoff_speed_m_s"] = v.takeoff_speed_m_s
    if v.model == "multicopter":
        specs.update(_specs(_PX4_MC_ROWS if flavour == PX4 else _ARDUPILOT_MC_ROWS))
    specs.update(_mission_specs(flavour))
    specs.update(_specs(_PX4_STORED if flavour == PX4 else _ARDUPILOT_STORED))
    specs.update(_specs(PX4_FAILURE_PARAMS if flavour == PX4 else ARDUPILOT_FAILURE_PARAMS))
    for name, s in specs.items():
        s.value = float(s.value)
        if not s.lo <= s.value <= s.hi:
            # Scenario values beyond a parameter's range: widen the range rather than lie.
            s.lo, s.hi = min(s.lo, s.value), max(s.hi, s.value)
        assert len(name) <= 16, name
    return ParamTable(specs, fixed, bytewise=flavour == PX4)


def _specs(rows: dict[str, tuple]) -> dict[str, _Spec]:
    return {k: _Spec(*r) for k, r in rows.items()}


# The multicopter model's controller parameters at the flavour's defaults and ranges.
# PX4: mc_pos_control multicopter_position_control_{gain,limits,}_params.yaml,
# multicopter_position_mode_params.yaml; mc_att_control_params.c (MC_*_P, release default).
_PX4_MC_ROWS: dict[str, tuple] = {
    "MPC_XY_VEL_P_ACC": (1.8, 1.2, 5.0),
    "MPC_XY_VEL_I_ACC": (0.4, 0.0, 60.0),
    "MPC_XY_VEL_D_ACC": (0.2, 0.1, 2.0),
    "MPC_Z_VEL_P_ACC": (4.0, 2.0, 15.0),
    "MPC_Z_VEL_I_ACC": (2.0, 0.2, 3.0),
    "MPC_Z_VEL_D_ACC": (0.0, 0.0, 2.0),
    "MPC_TILTMAX_AIR": (45.0, 20.0, 89.0),
    "MPC_THR_HOVER": (0.5, 0.1, 0.8),
    "MPC_THR_MIN": (0.12, 0.05, 0.5),
    "MPC_THR_MAX": (1.0, 0.0, 1.0),
    "MPC_THR_XY_MARG": (0.3, 0.0, 0.5),
    "MPC_ACC_HOR_MAX": (5.0, 2.0, 15.0),
    "MPC_VELD_LP": (5.0, 0.0, 50.0),
    "MC_ROLL_P": (6.5, 0.0, 12.0),
    "MC_PITCH_P": (6.5, 0.0, 12.0),
}
# ArduPilot Copter: AC_PosControl.cpp var_info and POSCONTROL_* defaults, AC_PosControl.h
# (POSCONTROL_JERK_XY/_Z), AC_WPNav (WPNAV_ACCEL_Z), Copter's ANGLE_MAX (AP_Int16, cdeg),
# AC_AttitudeControl.cpp (ATC_INPUT_TC), AC_AttitudeControl_Multi.cpp (ATC_ANG_*_P).
_ARDUPILOT_MC_ROWS: dict[str, tuple] = {
    "PSC_POSXY_P": (1.0, 0.5, 2.0),
    "PSC_VELXY_P": (2.0, 0.1, 6.0),
    "PSC_VELXY_I": (1.0, 0.02, 1.0),
    "PSC_VELXY_D": (0.5, 0.0, 1.0),
    "PSC_VELXY_IMAX": (1000.0, 0.0, 4500.0),
    "PSC_VELXY_FLTE": (5.0, 0.0, 100.0),
    "PSC_VELXY_FLTD": (5.0, 0.0, 100.0),
    "PSC_POSZ_P": (1.0, 1.0, 3.0),
    "PSC_VELZ_P": (5.0, 1.0, 8.0),
    "PSC_ACCZ_P": (0.5, 0.2, 1.5),
    "PSC_ACCZ_I": (1.0, 0.0, 3.0),
    "PSC_ACCZ_IMAX": (800.0, 0.0, 1000.0),
    "PSC_ACCZ_FLTE": (20.0, 1.0, 100.0),
    "PSC_JERK_XY": (5.0, 1.0, 20.0),
    "PSC_JERK_Z": (5.0, 5.0, 50.0),
    "PSC_ANGLE_MAX": (0.0, 0.0, 45.0),
    "WPNAV_ACCEL_Z": (100.0, 50.0, 500.0),
    "ANGLE_MAX": (3000.0, 1000.0, 8000.0, None, 1.0, MAV_PARAM_TYPE_INT16),
    "ATC_INPUT_TC": (0.15, 0.0, 1.0),
    "ATC_ANG_RLL_P": (4.5, 3.0, 12.0),
    "ATC_ANG_PIT_P": (4.5, 3.0, 12.0),
}


def _mission_specs(flavour: str) -> dict[str, _Spec]:
    """The mission's and the fence's parameters (mission_flight, fence), after the
    vehicle's: PX4 navigator_params.c NAV_ACC_RAD (10 m), NAV_MC_ALT_RAD (0.8 m), GF_ACTION;
    ArduPilot AC_WPNav WPNAV_RADIUS (cm), AC_Fence FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION."""
    if flavour == PX4:
        return {
            "NAV_ACC_RAD": _Spec(10.0, 0.05, 200.0),
            "NAV_MC_ALT_RAD": _Spec(0.8, 0.05, 200.0),
            "GF_ACTION": _Spec(2.0, 0.0, 5.0, mav_type=I32),  # geofence_params.c: Hold
        }
    return {
        "WPNAV_RADIUS": _Spec(200.0, 5.0, 1000.0),
        "FENCE_ENABLE": _Spec(0.0, 0.0, 1.0, mav_type=I8),  # AC_Fence.cpp: off until enabled
        "FENCE_TYPE": _Spec(7.0, 0.0, 15.0, mav_type=I8),  # max altitude | circle | polygons
        "FENCE_ACTION": _Spec(1.0, 0.0, 5.0, mav_type=I8),  # RTL or Land
        # AC_Circle.h defaults, read by mission_circle (LOITER_TURNS): cm, deg/s (> 0 cw).
        "CIRCLE_RADIUS": _Spec(1000.0, 0.0, 200000.0),
        "CIRCLE_RATE": _Spec(20.0, -90.0, 90.0),
    }


# Parameters at the flavour's defaults and types: most no model here reads (so a ground
# station's download and a client's get_param_int find what they look for); the manual-control
# ones (COM_RC_LOSS_T, COM_RCL_EXCEPT, COM_FAIL_ACT_T, NAV_RCL_ACT, MPC_VEL_MANUAL, MPC_MAN_Y_MAX;
# FS_THR_ENABLE, FS_OPTIONS, THR_DZ, PILOT_SPEED_UP/_DN, LOIT_SPEED) sim.sitl.manual_control
# reads. PX4: mavlink_params.c
# (MAV_*), system_params.c (SYS_*; SYS_FAILURE_EN 1 as the posix rcS sets it for SITL),
# commander_params.c (COM_*), navigator_params.c (NAV_*), rtl_params.c (RTL_*),
# battery_params.c (BAT_*), follow_target_params.c (FLW_TGT_*),
# multicopter_position_control_limits_params.yaml (MPC_XY_CRUISE), multicopter_position_mode_params
# .yaml (MPC_VEL_MANUAL), multicopter_stabilized_mode_params.yaml (MPC_MAN_Y_MAX).
_PX4_STORED: dict[str, tuple] = {
    "MAV_SYS_ID": (1, 1, 250, None, 1.0, I32),
    "MAV_COMP_ID": (1, 1, 250, None, 1.0, I32),
    "MAV_TYPE": (2, 0, 22, None, 1.0, I32),
    "SYS_AUTOSTART": (4001, 0, 9999999, None, 1.0, I32),
    "SYS_FAILURE_EN": (1, 0, 1, None, 1.0, I32),
    "EKF2_NOAID_TOUT": (5000000, 500000, 10000000, None, 1.0, I32),
    "COM_RC_LOSS_T": (0.5, 0.0, 35.0),
    "COM_RCL_EXCEPT": (0, 0, 31, None, 1.0, I32),
    "COM_FAIL_ACT_T": (5.0, 0.0, 25.0),
    "MPC_VEL_MANUAL": (10.0, 3.0, 20.0),
    "MPC_MAN_Y_MAX": (150.0, 0.0, 400.0),
    "MPC_MAN_TILT_MAX": (35.0, 1.0, 70.0),
    "COM_ARM_WO_GPS": (1, 0, 2, None, 1.0, I32),
    "COM_OBL_RC_ACT": (0, 0, 7, None, 1.0, I32),
    "NAV_RCL_ACT": (2, 0, 7, None, 1.0, I32),
    "NAV_DLL_ACT": (0, 0, 6, None, 1.0, I32),
    "MPC_XY_CRUISE": (5.0, 3.0, 20.0),
    "RTL_DESCEND_ALT": (30.0, 2.0, 100.0),
    "RTL_LAND_DELAY": (0.0, -1.0, 300.0),
    "BAT_LOW_THR": (0.15, 0.12, 0.5),
    "BAT_CRIT_THR": (0.07, 0.05, 0.5),
    "BAT_EMERGEN_THR": (0.05, 0.03, 0.5),
    "FLW_TGT_RS": (0.1, 0.0, 1.0),
    "FLW_TGT_HT": (8.0, 8.0, 1000.0),
    "FLW_TGT_DST": (8.0, 1.0, 1000.0),
    "FLW_TGT_FA": (180.0, -180.0, 180.0),
    "FLW_TGT_ALT_M": (0, 0, 2, None, 1.0, I32),
    "FLW_TGT_MAX_VEL": (5.0, 0.0, 20.0),
}
# AP_Follow.cpp var_info / AP_Follow.h (4.5), what sim.sitl.ap_follow reads: FOLL_ENABLE
# AP_Int8 (0), FOLL_SYSID AP_Int16 (0: the first heard), FOLL_DIST_MAX AP_Float (100 m; <= 0
# no limit), FOLL_OFS_TYPE AP_Int8, FOLL_OFS (AP_Vector3f: _X, _Y, _Z, m), FOLL_YAW_BEHAVE
# AP_Int8 (1), FOLL_POS_P (AC_P kP, 0.1), FOLL_ALT_TYPE AP_Int8 (1 relative), FOLL_OPTIONS
# AP_Int16. AP_Param takes values beyond @Range: the offsets' range is the largest FOLL_DIST_MAX.
_FOLL: dict[str, tuple] = {
    "FOLL_ENABLE": (0, 0, 1, None, 1.0, I8),
    "FOLL_SYSID": (0, 0, 255, None, 1.0, I16),
    "FOLL_DIST_MAX": (100.0, 0.0, 1000.0),
    "FOLL_OFS_TYPE": (0, 0, 1, None, 1.0, I8),
    **{f"FOLL_OFS_{a}": (0.0, -1000.0, 1000.0) for a in "XYZ"},
    "FOLL_YAW_BEHAVE": (1, 0, 3, None, 1.0, I8),
    "FOLL_POS_P": (0.1, 0.01, 1.0),
    "FOLL_ALT_TYPE": (1, 0, 1, None, 1.0, I8),
    "FOLL_OPTIONS": (0, 0, 1, None, 1.0, I16),
}
# ArduCopter Parameters.h/.cpp (SYSID_* AP_Int16, RTL_ALT_FINAL/RTL_CLIMB_MIN/RTL_SPEED
# AP_Int16, RTL_LOIT_TIME AP_Int32, FLTMODE1-6/FLTMODE_CH/FS_THR_ENABLE/FS_GCS_ENABLE/
# FS_EKF_ACTION AP_Int8, FS_THR_VALUE AP_Int16; FLIGHT_MODE_n default STABILIZE, config.h),
# AP_MotorsMatrix FRAME_CLASS/FRAME_TYPE AP_Int8; FS_OPTIONS AP_Int32 (default 16,
# GCS_CONTINUE_IF_PILOT_CONTROL), THR_DZ / PILOT_SPEED_UP / PILOT_SPEED_DN AP_Int16 (cm/s),
# AC_Loiter LOIT_SPEED AP_Float (cm/s, LOITER_SPEED_DEFAULT 1250).
_ARDUPILOT_STORED: dict[str, tuple] = {
    "SYSID_THISMAV": (1, 1, 255, None, 1.0, I16),
    "SYSID_MYGCS": (255, 1, 255, None, 1.0, I16),
    "RTL_ALT_FINAL": (0, 0, 1000, None, 1.0, I16),
    "RTL_CLIMB_MIN": (0, 0, 3000, None, 1.0, I16),
    "RTL_SPEED": (0, 0, 2000, None, 1.0, I16),
    "RTL_LOIT_TIME": (5000, 0, 60000, None, 1.0, I32),
    **{f"FLTMODE{i}": (0, 0, 29, None, 1.0, I8) for i in range(1, 7)},
    "FLTMODE_CH": (5, 0, 16, None, 1.0, I8),
    "FS_THR_ENABLE": (1, 0, 7, None, 1.0, I8),
    "FS_THR_VALUE": (975, 910, 1100, None, 1.0, I16),
    "FS_OPTIONS": (16, 0, 63, None, 1.0, I32),
    "THR_DZ": (100, 0, 300, None, 1.0, I16),
    "PILOT_SPEED_UP": (250, 50, 500, None, 1.0, I16),
    "PILOT_SPEED_DN": (0, 0, 500, None, 1.0, I16),
    "LOIT_SPEED": (1250.0, 20.0, 3500.0),
    "GUID_OPTIONS": (0, 0, 255, None, 1.0, I32),
    "FS_GCS_ENABLE": (0, 0, 7, None, 1.0, I8),
    "FS_EKF_ACTION": (1, 1, 3, None, 1.0, I8),
    "FRAME_CLASS": (1, 0, 15, None, 1.0, I8),
    "FRAME_TYPE": (1, 0, 19, None, 1.0, I8),
    **_FOLL,
}
