"""The snakevhc wire protocol: Zenoh key expressions and message encodings (schema 1).

Binary messages (state, cmd, telemetry) are little-endian, fixed layout, float64 payloads:
a 32-byte header then an array of float64 starting at byte 32 (8-byte aligned).

    offset size type  field
    0      2    bytes magic b"SV"
    2      1    u8    schema version (SCHEMA_VERSION)
    3      1    u8    message type: 1 state, 2 cmd, 3 telemetry
    4      2    u16   n: joints (N - 1) for state and cmd, field count for telemetry
    6      2    u16   flags (state: STATE_* bits; cmd / telemetry: CTRL_* bits)
    8      4    u32   epoch: random id of the sender's run (a new id means seq restarts)
    12     4    u32   reserved, 0
    16     8    u64   seq: sequence number, +1 per message within an epoch
    24     8    f64   t: sender's clock [s] (robot time for state, controller time otherwise)
    32     ...  f64[] payload

state payload: phi (n), theta_N, x_N, y_N, and when flags has HAS_RATES also phi_dot (n),
theta_N_dot, x_N_dot, y_N_dot: exactly the measurement vector y of ``Plant.measure()``.
cmd payload: u64 state_seq (the state it answers) at byte 32, then u (n) joint torques [N m].
telemetry payload: the values of TELEMETRY_FIELDS, in that order.

Events are UTF-8 JSON objects {"v": 1, "event": NAME, ...} with NAME one of reset, pause,
resume, estop, step, set ({"values": {"noise": {<[noise] table>}}}: the controller forwards
sensor-noise changes to a simulated robot). Decoders raise WireError on anything malformed
and never return non-finite state or torques.
"""
from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1
MAGIC = b"SV"
TYPE_STATE, TYPE_CMD, TYPE_TELEMETRY = 1, 2, 3
HEADER = struct.Struct("<2sBBHHIIQd")
HEADER_SIZE = HEADER.size  # 32
MAX_JOINTS = 1024

# state flags (robot -> controller)
ESTOP = 1 << 0             # latched e-stop: zero torque until a reset event
WATCHDOG_TRIPPED = 1 << 1  # no fresh command within the watchdog time: zero torque applied
SATURATED = 1 << 2         # the last applied command was clipped to u_max
PAUSED = 1 << 3            # the robot is paused (holds zero torque, time does not advance)
HAS_RATES = 1 << 4         # the payload carries the rates
LOCKSTEP = 1 << 5          # the robot waits for the command of each period
DIVERGED = 1 << 6          # the simulated state became non-finite: stopped
BAD_INPUT = 1 << 7         # a bad command was dropped since the last state
STATE_FLAG_NAMES = {ESTOP: "estop", WATCHDOG_TRIPPED: "watchdog", SATURATED: "saturated", PAUSED: "paused",
                    HAS_RATES: "has_rates", LOCKSTEP: "lockstep", DIVERGED: "diverged", BAD_INPUT: "bad_input"}
STATE_FLAGS_MASK = 0xFF

# controller flags (cmd, telemetry)
CTRL_STALE = 1 << 0          # state is stale: not commanding
CTRL_ESTIMATED_RATES = 1 << 1  # rates estimated by the filtered derivative
CTRL_FLAGS_MASK = 0x03

# telemetry fields of schema 1, in payload order
TELEMETRY_FIELDS = (
    "theta_ref", "v_ref", "h", "lam", "lam_dot", "phi0", "phi0_dot", "theta_N_err", "v_t", "v_n",
    "u_norm", "u_absmax", "u_lam", "u_phi0", "shape_err", "saturated", "end_passed",
    "px", "py", "theta_N", "state_seq", "state_age", "latency", "bad_msgs", "missed",
    "P1", "P2", "P3", "P4",
)
TELEMETRY_SIZE = len(TELEMETRY_FIELDS)

# set: {"values": {"noise": {...}}}; change: an entry of a dashboard's change log (who, t_robot, old, new)
EVENT_NAMES = ("reset", "pause", "resume", "estop", "step", "set", "change")
MAX_EVENT_BYTES = 4096

_ROBOT_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class WireError(ValueError):
    """A malformed or unacceptable message."""


@dataclass(frozen=True)
class Keys:
    """Key expressions of one robot."""

    robot: str
    state: str
    cmd: str
    telemetry: str
    params: str
    events: str
    alive_plant: str
    alive_controller: str


def keys(robot: str = "sim") -> Keys:
    """The key expressions under snakevhc/<robot>/ (robot id: 1-64 of [A-Za-z0-9_-])."""
    if not isinstance(robot, str) or not _ROBOT_RE.match(robot):
        raise WireError(f"robot id must be 1-64 characters of A-Z a-z 0-9 _ -, got {robot!r}")
    b = f"snakevhc/{robot}"
    return Keys(robot, f"{b}/state", f"{b}/cmd", f"{b}/telemetry", f"{b}/params", f"{b}/events",
                f"{b}/alive/plant", f"{b}/alive/controller")


@dataclass(frozen=True)
class StateMsg:
    """Robot -> controller: what the robot measures at robot time t."""

    seq: int
    t: float
    phi: np.ndarray
    theta_N: float
    head: np.ndarray
    rates: tuple | None = None  # (phi_dot (N-1), theta_N_dot, head_dot (2)) or None
    flags: int = 0
    epoch: int = 0

    @property
    def n_joints(self) -> int:
        return len(self.phi)


@dataclass(frozen=True)
class CmdMsg:
    """Controller -> robot: joint torques u answering state state_seq."""

    seq: int
    state_seq: int
    t: float
    u: np.ndarray
    flags: int = 0
    epoch: int = 0


@dataclass(frozen=True)
class TelemetryMsg:
    """Controller -> observers: the values of TELEMETRY_FIELDS (NaN: not available)."""

    seq: int
    t: float
    values: dict = field(default_factory=dict)
    flags: int = 0
    epoch: int = 0


def _u64(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) < 2**64:
        raise WireError(f"{name} must be an integer in [0, 2^64), got {v!r}")
    return int(v)


def _u32(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) < 2**32:
        raise WireError(f"{name} must be an integer in [0, 2^32), got {v!r}")
    return int(v)


def _header(buf, mtype):
    if not isinstance(buf, (bytes, bytearray, memoryview)):
        try:
            buf = bytes(buf)
        except Exception:
            raise WireError(f"payload must be bytes, got {type(buf).__name__}") from None
    if len(buf) < HEADER_SIZE:
        raise WireError(f"message too short: {len(buf)} bytes < header {HEADER_SIZE}")
    magic, ver, typ, n, flags, epoch, _res, seq, t = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r}")
    if ver != SCHEMA_VERSION:
        raise WireError(f"schema version {ver} not supported (this is {SCHEMA_VERSION})")
    if typ != mtype:
        raise WireError(f"message type {typ}, expected {mtype}")
    if not math.isfinite(t):
        raise WireError("non-finite time")
    if (len(buf) - HEADER_SIZE) % 8:
        raise WireError(f"payload of {len(buf) - HEADER_SIZE} bytes is not a whole number of float64")
    return buf, n, flags, epoch, seq, t


def _check_n(n):
    if not 1 <= n <= MAX_JOINTS:
        raise WireError(f"joint count {n} out of range 1..{MAX_JOINTS}")


def encode_state(msg: StateMsg) -> bytes:
    """Binary state message (see the module docstring)."""
    phi = np.ascontiguousarray(msg.phi, dtype="<f8").ravel()
    n = len(phi)
    _check_n(n)
    head = np.asarray(msg.head, dtype=float).ravel()
    if len(head) != 2:
        raise WireError("head must have 2 coordinates")
    flags = int(msg.flags) & ~HAS_RATES & STATE_FLAGS_MASK
    parts = [phi, np.array([msg.theta_N, head[0], head[1]], "<f8")]
    if msg.rates is not None:
        phid, thd, hd = msg.rates
        phid = np.asarray(phid, dtype="<f8").ravel()
        hd = np.asarray(hd, dtype="<f8").ravel()
        if len(phid) != n or len(hd) != 2:
            raise WireError("rates must be (phi_dot (N-1), theta_N_dot, head_dot (2))")
        parts += [phid, np.array([thd, hd[0], hd[1]], "<f8")]
        flags |= HAS_RATES
    payload = np.concatenate(parts)
    if not np.all(np.isfinite(payload)):
        raise WireError("state values must be finite")
    hdr = HEADER.pack(MAGIC, SCHEMA_VERSION, TYPE_STATE, n, flags, _u32("epoch", msg.epoch), 0,
                      _u64("seq", msg.seq), float(msg.t))
    return hdr + payload.tobytes()


def decode_state(buf) -> StateMsg:
    """Parse a state message; WireError on a wrong size, version, type, flags or non-finite value."""
    buf, n, flags, epoch, seq, t = _header(buf, TYPE_STATE)
    _check_n(n)
    if flags & ~STATE_FLAGS_MASK:
        raise WireError(f"unknown state flags 0x{flags:04x}")
    m = n + 3
    want = HEADER_SIZE + 8 * (2 * m if flags & HAS_RATES else m)
    if len(buf) != want:
        raise WireError(f"state message of {len(buf)} bytes, expected {want} for {n} joints"
                        f"{' with' if flags & HAS_RATES else ' without'} rates")
    v = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE).astype(float)
    if not np.all(np.isfinite(v)):
        raise WireError("non-finite value in state")
    rates = None
    if flags & HAS_RATES:
        rates = (v[m:m + n].copy(), float(v[m + n]), v[m + n + 1:m + n + 3].copy())
    return StateMsg(seq=seq, t=t, phi=v[:n].copy(), theta_N=float(v[n]), head=v[n + 1:n + 3].copy(),
                    rates=rates, flags=flags, epoch=epoch)


def encode_state_y(seq: int, t: float, N: int, y, flags: int = 0, with_rates: bool = True, epoch: int = 0) -> bytes:
    """Fast path: the state message of measurement y (2N + 4) without building a StateMsg."""
    m = N + 2
    v = np.ascontiguousarray(y, dtype="<f8")[:2 * m if with_rates else m]
    if len(v) != (2 * m if with_rates else m) or not np.isfinite(v).all():
        raise WireError("state values must be finite and match N")
    flags = (int(flags) & ~HAS_RATES & STATE_FLAGS_MASK) | (HAS_RATES if with_rates else 0)
    return HEADER.pack(MAGIC, SCHEMA_VERSION, TYPE_STATE, N - 1, flags, epoch, 0, seq, float(t)) + v.tobytes()


def decode_state_y(buf):
    """Fast path: (seq, t, flags, epoch, y, has_rates) with y the 2N + 4 measurement (zero rates if none)."""
    buf, n, flags, epoch, seq, t = _header(buf, TYPE_STATE)
    _check_n(n)
    if flags & ~STATE_FLAGS_MASK:
        raise WireError(f"unknown state flags 0x{flags:04x}")
    m = n + 3
    has = bool(flags & HAS_RATES)
    want = HEADER_SIZE + 8 * (2 * m if has else m)
    if len(buf) != want:
        raise WireError(f"state message of {len(buf)} bytes, expected {want} for {n} joints"
                        f"{' with' if has else ' without'} rates")
    v = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE)
    if not np.isfinite(v).all():
        raise WireError("non-finite value in state")
    y = np.zeros(2 * m)
    y[:len(v)] = v
    return seq, t, flags, epoch, y, has


def encode_cmd(msg: CmdMsg) -> bytes:
    """Binary command message: header, u64 state_seq, u (N-1) float64."""
    u = np.ascontiguousarray(msg.u, dtype="<f8").ravel()
    _check_n(len(u))
    if not np.all(np.isfinite(u)):
        raise WireError("torques must be finite")
    hdr = HEADER.pack(MAGIC, SCHEMA_VERSION, TYPE_CMD, len(u), int(msg.flags) & CTRL_FLAGS_MASK,
                      _u32("epoch", msg.epoch), 0, _u64("seq", msg.seq), float(msg.t))
    return hdr + struct.pack("<Q", _u64("state_seq", msg.state_seq)) + u.tobytes()


def decode_cmd(buf) -> CmdMsg:
    """Parse a command message; WireError on anything malformed or non-finite."""
    buf, n, flags, epoch, seq, t = _header(buf, TYPE_CMD)
    _check_n(n)
    want = HEADER_SIZE + 8 + 8 * n
    if len(buf) != want:
        raise WireError(f"cmd message of {len(buf)} bytes, expected {want} for {n} joints")
    if flags & ~CTRL_FLAGS_MASK:
        raise WireError(f"unknown cmd flags 0x{flags:04x}")
    (state_seq,) = struct.unpack_from("<Q", buf, HEADER_SIZE)
    u = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE + 8).astype(float)
    if not np.all(np.isfinite(u)):
        raise WireError("non-finite torque in cmd")
    return CmdMsg(seq=seq, state_seq=state_seq, t=t, u=u, flags=flags, epoch=epoch)


def encode_telemetry(msg: TelemetryMsg) -> bytes:
    """Binary telemetry: header, then TELEMETRY_FIELDS as float64 (missing fields are NaN)."""
    vals = np.array([float(msg.values.get(k, math.nan)) for k in TELEMETRY_FIELDS], "<f8")
    hdr = HEADER.pack(MAGIC, SCHEMA_VERSION, TYPE_TELEMETRY, TELEMETRY_SIZE, int(msg.flags) & CTRL_FLAGS_MASK,
                      _u32("epoch", msg.epoch), 0, _u64("seq", msg.seq), float(msg.t))
    return hdr + vals.tobytes()


def decode_telemetry(buf) -> TelemetryMsg:
    """Parse telemetry; values may be NaN (not available) or inf (e.g. P2 not yet settled)."""
    buf, n, flags, epoch, seq, t = _header(buf, TYPE_TELEMETRY)
    if n != TELEMETRY_SIZE or len(buf) != HEADER_SIZE + 8 * n:
        raise WireError(f"telemetry with {n} fields / {len(buf)} bytes, expected {TELEMETRY_SIZE} fields")
    v = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE)
    return TelemetryMsg(seq=seq, t=t, values={k: float(x) for k, x in zip(TELEMETRY_FIELDS, v)},
                        flags=flags, epoch=epoch)


def encode_event(name: str, **fields) -> bytes:
    """JSON event {"v": SCHEMA_VERSION, "event": name, ...fields}; names in EVENT_NAMES."""
    if name not in EVENT_NAMES:
        raise WireError(f"unknown event {name!r}; known: {', '.join(EVENT_NAMES)}")
    if "v" in fields or "event" in fields:
        raise WireError("event fields may not be named 'v' or 'event'")
    try:
        out = json.dumps({"v": SCHEMA_VERSION, "event": name, **fields}, allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise WireError(f"event fields must be finite JSON values: {exc}") from None
    if len(out) > MAX_EVENT_BYTES:
        raise WireError(f"event larger than {MAX_EVENT_BYTES} bytes")
    return out


def decode_event(buf) -> dict:
    """Parse an event; WireError on bad JSON, version or name."""
    try:
        b = bytes(buf)
    except Exception:
        raise WireError("event payload must be bytes") from None
    if len(b) > MAX_EVENT_BYTES:
        raise WireError(f"event larger than {MAX_EVENT_BYTES} bytes")
    try:
        d = json.loads(b.decode("utf-8"), parse_constant=_no_const)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise WireError(f"event is not JSON: {exc}") from None
    if not isinstance(d, dict):
        raise WireError("event must be a JSON object")
    if d.get("v") != SCHEMA_VERSION or isinstance(d.get("v"), bool):
        raise WireError(f"event schema version {d.get('v')!r} not supported (this is {SCHEMA_VERSION})")
    if d.get("event") not in EVENT_NAMES:
        raise WireError(f"unknown event {d.get('event')!r}; known: {', '.join(EVENT_NAMES)}")
    return d


def _no_const(c):
    raise WireError(f"non-finite number {c} in event")


def state_from_measurement(seq: int, t: float, N: int, y, flags: int = 0, with_rates: bool = True,
                           epoch: int = 0) -> StateMsg:
    """A StateMsg from Plant.measure()'s y = [phi, theta_N, x_N, y_N, phi_dot, theta_N_dot, x_N_dot, y_N_dot]."""
    y = np.asarray(y, float)
    n = N - 1
    rates = (y[N + 2:N + 2 + n].copy(), float(y[2 * N + 1]), y[2 * N + 2:2 * N + 4].copy()) if with_rates else None
    return StateMsg(seq=seq, t=t, phi=y[:n].copy(), theta_N=float(y[n]), head=y[N:N + 2].copy(), rates=rates,
                    flags=int(flags), epoch=epoch)


def measurement_from_state(msg: StateMsg):
    """(y, has_rates): the measurement vector (rates zero when the robot sent none)."""
    n = len(msg.phi)
    N = n + 1
    y = np.zeros(2 * N + 4)
    y[:n] = msg.phi
    y[n] = msg.theta_N
    y[N:N + 2] = msg.head
    if msg.rates is None:
        return y, False
    phid, thd, hd = msg.rates
    y[N + 2:N + 2 + n] = phid
    y[2 * N + 1] = thd
    y[2 * N + 2:2 * N + 4] = hd
    return y, True


def flag_names(flags: int) -> list[str]:
    """Names of the state flag bits set in flags."""
    return [name for bit, name in STATE_FLAG_NAMES.items() if flags & bit]
