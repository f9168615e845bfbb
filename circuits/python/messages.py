"""The flyloop messages as ctypes Structures, laid out exactly like the Rust `repr(C)` types
of the `protocol` crate.

iceoryx2 matches a payload on its type name, size and alignment only; it never compares field
layouts. So every Structure here carries the Rust `#[type_name]` in a static `type_name()` and
repeats the Rust fields in the same order with the same widths, and `layouts()` reports sizes,
alignments and field offsets so that a test can compare them with Rust's `size_of` and
`offset_of!` (tests/python_circuit.rs does).

Run `python3 messages.py` to print that report as JSON.

The constants below mirror `protocol` (header.rs, sensors_to_circuit.rs, modes.rs, control.rs,
services.rs); the same test compares them too.
"""

import ctypes
import json

# protocol/src/header.rs
PROTOCOL_VERSION = 3
# protocol/src/sensors_to_circuit.rs
MAX_MEASUREMENTS_PER_INTERVAL = 64
N_AFFERENTS = 12
MAX_SPIKES_PER_INTERVAL = 1024
# protocol/src/sim_to_sensors.rs: MAX_SAMPLES_PER_RECORD, the most steps one batch covers
MAX_STEPS_PER_BATCH = 513
# protocol/src/modes.rs
MAX_MODES = 12
# protocol/src/control.rs
MAX_SNAPSHOT_BYTES = 64 * 1024 - 64
AT_NEXT_INTERVAL = (1 << 64) - 1
# protocol/src/services.rs
QUEUE_DEPTH = 64
MAX_PORTS = 8
MAX_NODES = 16

# Afferent channels by slot (protocol::sensors_to_circuit::Afferent).
AFFERENTS = [
    "roll_rate_rad_s",
    "pitch_rate_rad_s",
    "yaw_rate_rad_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "altitude_m",
    "vertical_velocity_m_s",
    "forward_velocity_m_s",
    "lateral_velocity_m_s",
]

# Command modes by slot (protocol::modes::Mode).
MODES = [
    "stroke_offset",
    "amplitude_asymmetry",
    "wing_pitch_asymmetry",
    "amplitude_symmetric",
    "basis_pitch_torque",
    "basis_roll_torque",
    "basis_yaw_torque",
    "basis_vertical_force",
    "basis_forward_force",
    "stroke_offset_right",
    "stroke_offset_left",
]

# protocol::control::ControlKind
CONTROL_HAND_OVER = 1
CONTROL_STOP = 2
CONTROL_PEER_LOST = 3
CONTROL_SUCCESSOR_FAILED = 4
CONTROL_KINDS = {
    "HandOver": CONTROL_HAND_OVER,
    "Stop": CONTROL_STOP,
    "PeerLost": CONTROL_PEER_LOST,
    "SuccessorFailed": CONTROL_SUCCESSOR_FAILED,
}

# protocol::control::StatusKind
STATUS_READY = 1
STATUS_HANDED_OVER = 2
STATUS_TOOK_OVER = 3
STATUS_REFUSED = 4
STATUS_FAILED = 5
STATUS_POINT_DONE = 6
STATUS_PROGRESS = 7
STATUS_KINDS = {
    "Ready": STATUS_READY,
    "HandedOver": STATUS_HANDED_OVER,
    "TookOver": STATUS_TOOK_OVER,
    "Refused": STATUS_REFUSED,
    "Failed": STATUS_FAILED,
    "PointDone": STATUS_POINT_DONE,
    "Progress": STATUS_PROGRESS,
}


class Header(ctypes.Structure):
    """protocol::Header: the common header of every message (48 bytes)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("run_id", ctypes.c_uint64),
        ("sender_instance_id", ctypes.c_uint64),
        ("interval", ctypes.c_uint64),
        ("sim_time_ns", ctypes.c_int64),
        ("sequence", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Header"


class Measurement(ctypes.Structure):
    """protocol::sensors_to_circuit::Measurement: one measurement taken at `t_s`."""

    _fields_ = [
        ("index", ctypes.c_uint64),
        ("sample_step", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("afferents", ctypes.c_double * N_AFFERENTS),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Measurement"


class Spike(ctypes.Structure):
    """protocol::sensors_to_circuit::Spike: one haltere sensillum spike."""

    _fields_ = [
        ("step", ctypes.c_uint64),
        ("haltere", ctypes.c_uint16),
        ("field", ctypes.c_uint16),
        ("unit", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Spike"


class MeasurementBatch(ctypes.Structure):
    """protocol::sensors_to_circuit::MeasurementBatch: one interval's measurements, its step
    clock and its sensilla spikes (the Python circuit reads only the measurements)."""

    _fields_ = [
        ("header", Header),
        ("n", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("items", Measurement * MAX_MEASUREMENTS_PER_INTERVAL),
        ("first_step", ctypes.c_uint64),
        ("n_steps", ctypes.c_uint32),
        ("n_spikes", ctypes.c_uint32),
        ("dropped_spikes", ctypes.c_uint32),
        ("reserved2", ctypes.c_uint32),
        ("dt_s", ctypes.c_double),
        ("wingbeat_phase", ctypes.c_double * MAX_STEPS_PER_BATCH),
        ("spikes", Spike * MAX_SPIKES_PER_INTERVAL),
    ]

    @staticmethod
    def type_name():
        return "flyloop::MeasurementBatch"


class Command(ctypes.Structure):
    """protocol::circuit_to_sim::Command: the answer to one measurement."""

    _fields_ = [
        ("measurement_index", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("amplitudes", ctypes.c_double * MAX_MODES),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Command"


class CommandBatch(ctypes.Structure):
    """protocol::circuit_to_sim::CommandBatch: the commands answering one interval."""

    _fields_ = [
        ("header", Header),
        ("n", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("items", Command * MAX_MEASUREMENTS_PER_INTERVAL),
    ]

    @staticmethod
    def type_name():
        return "flyloop::CommandBatch"


class Control(ctypes.Structure):
    """protocol::control::Control: a control from the launcher."""

    _fields_ = [
        ("header", Header),
        ("kind", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("target_instance", ctypes.c_uint64),
        ("successor_instance", ctypes.c_uint64),
        ("at_interval", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Control"


class Status(ctypes.Structure):
    """protocol::control::Status: a report from a process."""

    _fields_ = [
        ("header", Header),
        ("kind", ctypes.c_uint32),
        ("detail", ctypes.c_uint32),  # TookOver: 1 + values inherited; 0: not said
        ("instance", ctypes.c_uint64),
        ("interval", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "flyloop::Status"


class SnapshotMsg(ctypes.Structure):
    """protocol::control::SnapshotMsg: a circuit's whole state as JSON text."""

    _fields_ = [
        ("header", Header),
        ("len", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("json", ctypes.c_uint8 * MAX_SNAPSHOT_BYTES),
    ]

    @staticmethod
    def type_name():
        return "flyloop::SnapshotMsg"


# Every message type, in the order the report lists them.
MESSAGE_TYPES = [
    Header,
    Measurement,
    Spike,
    MeasurementBatch,
    Command,
    CommandBatch,
    Control,
    Status,
    SnapshotMsg,
]


def layout(t):
    """Size, alignment, type name and field offsets of one Structure."""
    return {
        "type_name": t.type_name(),
        "size": ctypes.sizeof(t),
        "align": ctypes.alignment(t),
        "fields": {name: getattr(t, name).offset for name, _ in t._fields_},
    }


def layouts():
    """The whole report: every message layout, the constants and the slot names."""
    return {
        "types": {t.__name__: layout(t) for t in MESSAGE_TYPES},
        "constants": {
            "PROTOCOL_VERSION": PROTOCOL_VERSION,
            "MAX_MEASUREMENTS_PER_INTERVAL": MAX_MEASUREMENTS_PER_INTERVAL,
            "N_AFFERENTS": N_AFFERENTS,
            "MAX_SPIKES_PER_INTERVAL": MAX_SPIKES_PER_INTERVAL,
            "MAX_STEPS_PER_BATCH": MAX_STEPS_PER_BATCH,
            "MAX_MODES": MAX_MODES,
            "MAX_SNAPSHOT_BYTES": MAX_SNAPSHOT_BYTES,
            "AT_NEXT_INTERVAL": AT_NEXT_INTERVAL,
            "QUEUE_DEPTH": QUEUE_DEPTH,
            "MAX_PORTS": MAX_PORTS,
            "MAX_NODES": MAX_NODES,
        },
        "afferents": AFFERENTS,
        "modes": MODES,
        "control_kinds": CONTROL_KINDS,
        "status_kinds": STATUS_KINDS,
    }


if __name__ == "__main__":
    print(json.dumps(layouts(), indent=2, sort_keys=True))
