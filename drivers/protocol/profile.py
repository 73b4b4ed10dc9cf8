"""CiA 402 / CiA 301 facts shared by the master and the twin node: indexes, state tables, codes.

Statusword and controlword tables are those of CiA 402 part 2 (also in the engineering
notes, section 4). A linear motor reuses the "torque" objects for force: 0x6076 rated force
in mN, 0x6071 / 0x6072 / 0x6077 / 0x60B2 in per mille of 0x6076.
"""

from __future__ import annotations

# --- CiA 301 communication objects
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
COB_ID_SYNC = 0x1005
CYCLE_PERIOD = 0x1006          # us; the SYNC period the drive expects
HEARTBEAT_CONSUMER = 0x1016    # sub n: node id << 16 | time ms: the heartbeats the node watches
HEARTBEAT_TIME = 0x1017        # ms; 0 = no heartbeat
IDENTITY = 0x1018
RPDO_COMM, RPDO_MAP = 0x1400, 0x1600   # + n for RPDO n+1
TPDO_COMM, TPDO_MAP = 0x1800, 0x1A00
WATCHDOG_CYCLES = 0x2000       # manufacturer-specific (twin): SYNC/RPDO loss tolerated, cycles

# --- CiA 402 drive objects
ERROR_CODE = 0x603F
ABORT_CONNECTION = 0x6007      # what to do when the master is lost: 0 none, 1 fault, 2 disable, 3 quick stop
QUICK_STOP_OPTION = 0x605A     # 0 disable at once, 1-3 stop then disable, 5-7 stop and hold
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064       # increments
FOLLOWING_ERROR_WINDOW = 0x6065  # increments
VELOCITY_ACTUAL = 0x606C       # increments/s
TARGET_TORQUE = 0x6071         # per mille of rated
MAX_TORQUE = 0x6072            # per mille of rated
RATED_TORQUE = 0x6076          # mN for a linear motor
TORQUE_ACTUAL = 0x6077         # per mille of rated
TARGET_POSITION = 0x607A       # increments (CST: following-error monitoring only)
SOFTWARE_POSITION_LIMIT = 0x607D  # sub1 min, sub2 max, increments
ENCODER_RESOLUTION = 0x608F    # sub1 increments per sub2 "revolutions" (here: per metre)
GEAR_RATIO = 0x6091            # sub1 motor revolutions per sub2 shaft revolutions
FEED_CONSTANT = 0x6092         # sub1 feed (position units) per sub2 shaft revolutions
SI_UNIT_POSITION = 0x60A8      # bits 31-24 power of ten (signed), 23-16 unit (0x01 metre)
TORQUE_OFFSET = 0x60B2         # per mille of rated
INTERPOLATION_PERIOD = 0x60C2  # sub1 value, sub2 power of ten (s)
SUPPORTED_MODES = 0x6502

MODE_CST = 10                  # cyclic synchronous torque

# --- COB-IDs (CiA 301 predefined connection set)
NMT_COB = 0x000
SYNC_COB = 0x080
EMCY_BASE = 0x080
TPDO1_BASE, RPDO1_BASE = 0x180, 0x200
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600
HEARTBEAT_BASE = 0x700

# --- NMT
NMT_START, NMT_STOP, NMT_PREOP, NMT_RESET_NODE, NMT_RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82
NMT_INITIALISING, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
NMT_NAMES = {0x00: "initialising", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}

# --- CiA 402 states: name -> (statusword mask, value)
NOT_READY = "not ready to switch on"
SWITCH_ON_DISABLED = "switch on disabled"
READY_TO_SWITCH_ON = "ready to switch on"
SWITCHED_ON = "switched on"
OPERATION_ENABLED = "operation enabled"
QUICK_STOP_ACTIVE = "quick stop active"
FAULT_REACTION_ACTIVE = "fault reaction active"
FAULT = "fault"

STATUSWORD_STATES = (          # checked in this order
    (0x4F, 0x00, NOT_READY),
    (0x4F, 0x40, SWITCH_ON_DISABLED),
    (0x6F, 0x21, READY_TO_SWITCH_ON),
    (0x6F, 0x23, SWITCHED_ON),
    (0x6F, 0x27, OPERATION_ENABLED),
    (0x6F, 0x07, QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, FAULT),
)
STATE_BITS = {name: value for _, value, name in STATUSWORD_STATES}   # the bits a drive shows
SW_VOLTAGE_ENABLED = 0x0010    # bit 4
SW_REMOTE = 0x0200             # bit 9: controlled over the network
SW_INTERNAL_LIMIT = 0x0800     # bit 11: force limited
SW_TARGET_USED = 0x1000        # bit 12 in CST: the target torque is being followed

# Controlword commands (values the master writes)
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_FAULT_RESET = 0x80          # acts on the rising edge of bit 7


def units_per_increment(enc_inc, enc_rev, motor_rev, shaft_rev, feed, feed_rev) -> float:
    """CiA 402 factor group: position units (of 0x6064) per encoder increment, from 0x608F
    (increments per motor revolution), 0x6091 (motor per shaft revolutions) and 0x6092
    (feed, in position units, per shaft revolution)."""
    return (feed / feed_rev) / ((enc_inc / enc_rev) * (motor_rev / shaft_rev))


def state_of(statusword: int) -> str:
    for mask, value, name in STATUSWORD_STATES:
        if statusword & mask == value:
            return name
    return f"unknown (statusword 0x{statusword:04X})"


# --- EMCY error codes (CiA 301 / CiA 402): the ones the twin sends, then a table to decode
# any drive's. The first hex digit is the class (CiA 301 table "emergency error codes").
EMCY_NO_ERROR = 0x0000
EMCY_SYNC_LOST = 0x8100        # communication, generic: SYNC stopped
EMCY_HEARTBEAT = 0x8130        # life guard / heartbeat error: the master's heartbeat stayed away
EMCY_PDO_LENGTH = 0x8210       # PDO not processed due to length error
EMCY_RPDO_TIMEOUT = 0x8250     # RPDO timeout
EMCY_EXCESS_FORCE = 0x8311     # excess torque: target above 0x6072
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_POSITION_LIMIT = 0x8612   # reference limit
EMCY_TEXT = {
    0x0000: "no error (error reset)", 0x1000: "generic error",
    0x2000: "current", 0x2100: "current, device input side", 0x2200: "current inside the device",
    0x2300: "current, device output side", 0x2310: "continuous over-current (output)",
    0x2320: "short circuit / earth leakage (output)", 0x2330: "earth leakage (output)",
    0x2340: "short circuit (output)",
    0x3000: "voltage", 0x3100: "mains voltage", 0x3200: "voltage inside the device",
    0x3210: "DC link over-voltage", 0x3220: "DC link under-voltage", 0x3300: "output voltage",
    0x4000: "temperature", 0x4100: "ambient temperature", 0x4200: "device temperature",
    0x4210: "excess temperature device", 0x4310: "excess temperature drive",
    0x5000: "device hardware", 0x5500: "data storage",
    0x6000: "device software", 0x6100: "internal software", 0x6200: "user software",
    0x6300: "data set", 0x6320: "parameter error",
    0x7000: "additional modules", 0x7300: "sensor", 0x7305: "incremental encoder",
    0x7500: "communication",
    0x8000: "monitoring", EMCY_SYNC_LOST: "SYNC lost", 0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode", EMCY_HEARTBEAT: "life guard / heartbeat error",
    0x8140: "recovered from bus-off", 0x8150: "CAN-ID collision",
    0x8200: "protocol error", EMCY_PDO_LENGTH: "PDO length error", 0x8220: "PDO length exceeded",
    0x8230: "DAM MPDO not processed", 0x8240: "unexpected SYNC data length",
    EMCY_RPDO_TIMEOUT: "RPDO timeout",
    0x8300: "torque control", EMCY_EXCESS_FORCE: "excess torque (target force above 0x6072)",
    0x8400: "velocity speed controller", 0x8500: "position controller",
    0x8600: "positioning controller", EMCY_FOLLOWING_ERROR: "following error",
    EMCY_POSITION_LIMIT: "position limit (reference limit)",
    0x9000: "external error", 0xF000: "additional functions", 0xFF00: "device specific",
}
_EMCY_CLASSES = {0x1: "generic", 0x2: "current", 0x3: "voltage", 0x4: "temperature",
                 0x5: "device hardware", 0x6: "device software", 0x7: "additional modules",
                 0x8: "monitoring", 0x9: "external", 0xF: "additional functions / device specific"}


def emcy_text(code: int) -> str:
    """A decoded EMCY error code: the standard's name, or its class and the code."""
    if code in EMCY_TEXT:
        return EMCY_TEXT[code]
    for general in (code & 0xFFF0, code & 0xFF00, code & 0xF000):   # most specific known group
        if general in EMCY_TEXT and general:
            return f"{EMCY_TEXT[general]} (0x{code:04X})"
    return f"{_EMCY_CLASSES.get(code >> 12, 'unknown class')} error 0x{code:04X}"


# Error register (0x1001) bits
ERR_GENERIC, ERR_COMMUNICATION, ERR_PROFILE = 0x01, 0x10, 0x20
