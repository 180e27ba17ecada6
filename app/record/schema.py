"""Channels of a snakevhc recording and the JSON encoding of their messages.

Every message is one JSON object; every channel has a JSON schema (``jsonschema`` encoding),
so Foxglove, Lichtblick and PlotJuggler open the file unchanged. Topics are
``/snakevhc/<robot>/<name>``. Simulated recordings (``run --out x.mcap``, sessions):

    state      one per period: the measurement y of that period (sensor noise included)
    cmd        one per period: the torques applied in that period (after saturation / e-stop)
    telemetry  one per period: the per-period record fields of the compiled loop
    events     every event (estop, reset, ...), at the period index it took effect
    params     every accepted parameter change, at the period index it took effect
    scenario   the scenario TOML at the start and after every reset
    start      a recording that starts mid-run (the dashboard's Files panel): the simulation's state
               then (plant x, compensators cs, path hints, period k, the noise streams' start period)

Per-period messages carry ``n`` (period index since the recording started, monotone),
``k`` (the robot's period index, 0 after a reset) and ``t`` (robot time, s). Log times
are recording time in ns: n * control_period for simulated recordings, the receive wall
clock for bus recordings. Non-finite numbers are written as null.
"""
from __future__ import annotations

import json

import msgspec

KIND_SIMULATION = "simulation"
KIND_BUS = "bus"
FORMAT_VERSION = 1
CHANNELS = ("state", "cmd", "telemetry", "events", "params", "scenario", "start")
PERIOD_CHANNELS = ("state", "cmd", "telemetry")
METADATA_NAME = "snakevhc"

_ENC = msgspec.json.Encoder()


def topic(robot: str, name: str) -> str:
    """The MCAP topic of channel ``name`` of ``robot``."""
    return f"/snakevhc/{robot}/{name}"


def encode(obj) -> bytes:
    """Compact JSON (shortest round-trip floats; NaN and infinities become null)."""
    return _ENC.encode(obj)


# ---- JSON schemas -----------------------------------------------------------------------------

_NUM = {"type": "number"}  # non-finite values are written as null
_INT = {"type": "integer"}
_ARR = {"type": "array", "items": _NUM}
# A table of any keys. Foxglove and Lichtblick parse JSON schemas into message definitions and
# accept only single-type properties (boolean, string, number, integer, array of those or of
# objects, object with properties): no type lists, no property-less objects.
FREE = {"type": "object", "properties": {}, "additionalProperties": True}


def object_schema(title: str, props: dict, required=None) -> bytes:
    return json.dumps({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
                       "type": "object", "properties": props,
                       "required": list(required if required is not None else props)}).encode()


NUM, ARR = _NUM, _ARR
_IDX = {"n": {**_INT, "description": "period index since the recording started"},
        "k": {**_INT, "description": "robot period index (0 after a reset)"},
        "t": {**_NUM, "description": "robot time [s]"}}
STATE_FIELDS = ("phi", "theta_N", "x_N", "y_N", "phi_dot", "theta_N_dot", "x_N_dot", "y_N_dot")


def state_schema() -> bytes:
    """The measurement y of Plant.measure(): joint angles, head angle and position, their rates."""
    p = dict(_IDX)
    for f in STATE_FIELDS:
        p[f] = _ARR if f in ("phi", "phi_dot") else _NUM
    return object_schema("snakevhc.State", p)


def cmd_schema() -> bytes:
    p = dict(_IDX)
    p["u"] = {**_ARR, "description": "applied joint torques [N m]"}
    p["estop"] = {"type": "boolean"}
    return object_schema("snakevhc.Command", p)


def record_schema(fields) -> bytes:
    p = dict(_IDX)
    for f in fields:
        if f not in p:
            p[f] = _NUM
    return object_schema("snakevhc.Record", p)


def event_schema() -> bytes:
    return object_schema("snakevhc.Event", {**_IDX, "seq": _INT, "event": {"type": "string"},
                                   "fields": FREE}, required=("seq", "event"))


def params_schema() -> bytes:
    return object_schema("snakevhc.Params", {**_IDX, "seq": _INT, "set": FREE,
                                    "scenario": FREE}, required=("seq", "set"))


def scenario_schema() -> bytes:
    return object_schema("snakevhc.Scenario", {**_IDX, "seq": _INT, "toml": {"type": "string"}},
                required=("seq", "toml"))


def start_schema() -> bytes:
    arr = {**_ARR, "description": "the Simulation array of that name (app.runtime.simulation.Simulation.snapshot)"}
    return object_schema("snakevhc.Start", {**_IDX, "seq": _INT, "status": _INT, "noise_start": _INT,
                                            "x": arr, "cs": arr, "hint": arr, "hint_true": arr},
                         required=("seq", "status", "noise_start", "x", "cs", "hint", "hint_true"))


# ---- the reference per-period encoders: one msgspec object per period (a chunk at a time) ---------
# The recorder writes with the fast encoder (app.record.encode: same field names, same values,
# checked against these by a test); these stay as the plain statement of each message.

def _split(blob: bytes) -> list[bytes]:
    """b'[{..},{..}]' -> [b'{..}', b'{..}'] (numbers and arrays never contain '},{')."""
    if len(blob) <= 2:
        return []
    parts = blob[2:-2].split(b"},{")
    return [b"{" + p + b"}" for p in parts]


_State = msgspec.defstruct("State", [("n", int), ("k", int), ("t", float), ("phi", list), ("theta_N", float),
                                      ("x_N", float), ("y_N", float), ("phi_dot", list), ("theta_N_dot", float),
                                      ("x_N_dot", float), ("y_N_dot", float)])
_Cmd = msgspec.defstruct("Cmd", [("n", int), ("k", int), ("t", float), ("u", list), ("estop", bool)])
_record_structs: dict = {}


def _record_struct(fields):
    fields = tuple(fields)
    s = _record_structs.get(fields)
    if s is None:
        rest = [(f, float) for f in fields if f not in ("n", "k", "t")]
        s = msgspec.defstruct("Record", [("n", int), ("k", int), ("t", float)] + rest)
        _record_structs[fields] = s
    return s


def encode_states(n0: int, k0: int, t, ys) -> list[bytes]:
    """One state message per row of ys (m, 2N + 4); t (m,) robot times."""
    m, w = ys.shape
    j = (w - 6) // 2  # joints N - 1
    S = _State
    out = [S(n0 + i, k0 + i, ti, r[:j], r[j], r[j + 1], r[j + 2], r[j + 3:2 * j + 3], r[2 * j + 3], r[2 * j + 4],
             r[2 * j + 5]) for i, (ti, r) in enumerate(zip(t.tolist(), ys.tolist()))]
    return _split(_ENC.encode(out))


def encode_cmds(n0: int, k0: int, t, us, estop: bool) -> list[bytes]:
    """One command message per row of us (m, N - 1)."""
    C = _Cmd
    e = bool(estop)
    return _split(_ENC.encode([C(n0 + i, k0 + i, ti, r, e) for i, (ti, r) in enumerate(zip(t.tolist(),
                                                                                          us.tolist()))]))


def encode_records(n0: int, k0: int, names, rec) -> list[bytes]:
    """One telemetry message per record row (columns ``names``; 't' among them)."""
    S = _record_struct(names)
    it = names.index("t")
    cols = [i for i, f in enumerate(names) if f not in ("n", "k", "t")]
    rows = rec[:, [it] + cols].tolist()
    return _split(_ENC.encode([S(n0 + i, k0 + i, *r) for i, r in enumerate(rows)]))
