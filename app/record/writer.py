"""Write snakevhc recordings as MCAP files, in this process or in a background process.

``McapRecorder`` owns the file: channels with JSON schemas (see ``schema``), the metadata
record ``snakevhc`` (kind, robot, format version, control period), and one message per
period on state/cmd/telemetry. Encoding 1 kHz JSON in Python costs more than the compiled
loop itself (see ``snakevhc bench record``), so ``BackgroundRecorder`` does the encoding and
writing in a child process: the loop only hands over its chunks of arrays.
"""
from __future__ import annotations

import json
import pickle
import queue
import subprocess
import sys
import threading
import time

import numpy as np
from mcap.writer import CompressionType, Writer

from snakevhc.app.record import schema

COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class McapRecorder:
    """An open MCAP recording; every method writes at once (see the module docstring)."""

    def __init__(self, path, robot: str = "sim", kind: str = schema.KIND_SIMULATION,
                 record_fields=(), compression: str = "zstd", chunk_size: int = 4 << 20, extra_meta=None):
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSION)}, got {compression!r}")
        self.path = str(path)
        self.robot = robot
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=COMPRESSION[compression])
        self._w.start(profile="", library="snakevhc")
        self.record_fields = tuple(record_fields)
        self._ch: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.meta = {"kind": kind, "robot": robot, "format": str(schema.FORMAT_VERSION)}
        self.meta.update({k: str(v) for k, v in (extra_meta or {}).items()})
        self.closed = False

    def channel(self, name: str, schema_name: str, schema_json: bytes) -> int:
        """Register channel ``name`` (once) and return its id."""
        if name not in self._ch:
            sid = self._w.register_schema(name=schema_name, encoding="jsonschema", data=schema_json)
            self._ch[name] = self._w.register_channel(topic=schema.topic(self.robot, name),
                                                      message_encoding="json", schema_id=sid)
            self._seq[name] = 0
            self.counts[name] = 0
        return self._ch[name]

    def _default_channel(self, name: str) -> int:
        if name in self._ch:
            return self._ch[name]
        makers = {"state": ("snakevhc.State", schema.state_schema),
                  "cmd": ("snakevhc.Command", schema.cmd_schema),
                  "telemetry": ("snakevhc.Record", lambda: schema.record_schema(self.record_fields)),
                  "events": ("snakevhc.Event", schema.event_schema),
                  "params": ("snakevhc.Params", schema.params_schema),
                  "scenario": ("snakevhc.Scenario", schema.scenario_schema)}
        title, make = makers[name]
        return self.channel(name, title, make())

    def write(self, name: str, log_ns: int, data: bytes) -> None:
        """One message on channel ``name`` (registered, or one of schema.CHANNELS)."""
        cid = self._default_channel(name)
        s = self._seq[name]
        self._w.add_message(channel_id=cid, log_time=int(log_ns), data=data, publish_time=int(log_ns), sequence=s)
        self._seq[name] = s + 1
        self.counts[name] += 1

    def write_many(self, name: str, log_ns, datas) -> None:
        cid = self._default_channel(name)
        add = self._w.add_message
        s = self._seq[name]
        for i, (ns, d) in enumerate(zip(log_ns, datas)):
            add(cid, ns, d, ns, s + i)
        self._seq[name] = s + len(datas)
        self.counts[name] += len(datas)

    def periods(self, n0: int, ns0: int, T_ns: int, k0: int, rec, ys, us, estop: bool = False) -> None:
        """One state, cmd and telemetry message per period; rec rows carry the record fields."""
        m = len(rec)
        if not m:
            return
        it = self.record_fields.index("t")
        t = rec[:, it]
        log = (ns0 + T_ns * np.arange(m, dtype=np.int64)).tolist()
        self.write_many("state", log, schema.encode_states(n0, k0, t, ys))
        self.write_many("cmd", log, schema.encode_cmds(n0, k0, t, us, estop))
        self.write_many("telemetry", log, schema.encode_records(n0, k0, self.record_fields, rec))

    def set_meta(self, **kw) -> None:
        """Extra key/values for the ``snakevhc`` metadata record (written on close)."""
        self.meta.update({k: str(v) for k, v in kw.items()})

    def set_meta_dict(self, kw: dict) -> None:
        self.set_meta(**kw)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._w.add_metadata(schema.METADATA_NAME, self.meta)
        self._w.finish()
        self._f.close()

    # the recorder interface shared with BackgroundRecorder
    def message(self, name: str, log_ns: int, obj) -> None:
        self.write(name, log_ns, schema.encode(obj))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _child_main(stdin, stdout) -> int:
    """The writer process: unpickle (op, args) items from stdin until None, then print the counts."""
    _op, args, kw = pickle.load(stdin)
    rec = McapRecorder(*args, **kw)
    try:
        while True:
            item = pickle.load(stdin)
            if item is None:
                break
            op, a = item
            getattr(rec, op)(*a)
    finally:
        rec.close()
        stdout.write(json.dumps(rec.counts).encode() + b"\n")
        stdout.flush()
    return 0


class BackgroundRecorder:
    """McapRecorder's interface, executed by a child process; the caller only queues arrays.

    A feeder thread pickles the queued items into the child's stdin (numpy arrays go through
    as raw buffers). ``max_chunks`` bounds the queue (memory): when the writer falls that far
    behind, the loop waits for it (``waited_s`` says how long in total).
    """

    def __init__(self, path, robot: str = "sim", kind: str = schema.KIND_SIMULATION, record_fields=(),
                 compression: str = "zstd", max_chunks: int = 64, extra_meta=None):
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSION)}, got {compression!r}")
        kw = dict(robot=robot, kind=kind, record_fields=tuple(record_fields), compression=compression,
                  extra_meta=extra_meta)
        self.path = str(path)
        self._proc = subprocess.Popen([sys.executable, "-m", "snakevhc.app.record.writer"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        pickle.dump(("init", (self.path,), kw), self._proc.stdin, protocol=5)
        self._q: queue.Queue = queue.Queue(maxsize=max_chunks)
        self._error = None
        self._feeder = threading.Thread(target=self._feed, daemon=True, name="snakevhc-recorder-feed")
        self._feeder.start()
        self.counts = None
        self.waited_s = 0.0
        self.close_wait_s = 0.0
        self.closed = False

    def _feed(self):
        out = self._proc.stdin
        try:
            while True:
                item = self._q.get()
                pickle.dump(item, out, protocol=5)
                if item is None:
                    break
        except (BrokenPipeError, OSError) as exc:
            self._error = exc
        finally:
            try:
                out.close()
            except OSError:
                pass

    def _put(self, op, *a):
        if self._error is not None or self._proc.poll() is not None:
            raise RuntimeError(f"the recorder of {self.path} stopped (exit code {self._proc.poll()}): {self._error}")
        try:
            self._q.put_nowait((op, a))
        except queue.Full:
            t0 = time.perf_counter()
            while True:
                if self._error is not None or self._proc.poll() is not None:
                    raise RuntimeError(f"the recorder of {self.path} stopped (exit code {self._proc.poll()})") from None
                try:
                    self._q.put((op, a), timeout=0.5)
                    break
                except queue.Full:
                    continue
            self.waited_s += time.perf_counter() - t0

    def periods(self, n0, ns0, T_ns, k0, rec, ys, us, estop=False):
        self._put("periods", n0, ns0, T_ns, k0, rec, ys, us, estop)

    def message(self, name, log_ns, obj):
        self._put("message", name, log_ns, obj)

    def set_meta(self, **kw):
        self._put("set_meta_dict", kw)

    def close(self, timeout: float | None = None) -> None:
        """Finish the file (waits for the writer to drain its queue)."""
        if self.closed:
            return
        self.closed = True
        t0 = time.perf_counter()
        self._q.put(None)
        self._feeder.join(timeout)
        try:
            line = self._proc.stdout.read()
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise TimeoutError(f"the recorder of {self.path} did not finish within {timeout} s") from None
        finally:
            self.close_wait_s = time.perf_counter() - t0
        if self._proc.returncode != 0:
            raise RuntimeError(f"the recorder of {self.path} failed (exit code {self._proc.returncode})")
        self.counts = json.loads(line.decode() or "null")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


if __name__ == "__main__":
    sys.exit(_child_main(sys.stdin.buffer, sys.stdout.buffer))
