"""Write snakevhc recordings as MCAP files, in this process or in a background process.

``McapRecorder`` owns the file: channels with JSON schemas (see ``schema``), the metadata
record ``snakevhc`` (kind, robot, format version, control period), and one message per
period on state/cmd/telemetry. Encoding 1 kHz JSON in Python costs more than the compiled
loop itself (see ``snakevhc bench record``), so ``BackgroundRecorder`` does the encoding and
writing in a child process: the loop only hands over its chunks of arrays.
"""
from __future__ import annotations

import gc
import json
import os
import pickle
import queue
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from snakevhc.app.record import schema

# MCAP Message record: opcode, record length, channel id, sequence, log time, publish time, then the data
_MSG_HDR = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")])
_MSG_OPCODE = 0x05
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
        self.bulk = True  # vectorised Message records (see _bulk); False: one add_message per message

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
                  "scenario": ("snakevhc.Scenario", schema.scenario_schema),
                  "start": ("snakevhc.Start", schema.start_schema)}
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
        """Messages on one channel; log_ns a list of int ns (non-decreasing), datas a list of bytes."""
        cid = self._default_channel(name)
        s = self._seq[name]
        if not datas:
            return
        if not (self.bulk and self._bulk(cid, log_ns, datas, s)):
            add = self._w.add_message
            for i, (ns, d) in enumerate(zip(log_ns, datas)):
                add(cid, ns, d, ns, s + i)
        self._seq[name] = s + len(datas)
        self.counts[name] += len(datas)

    def _bulk(self, cid, log_ns, datas, seq0) -> bool:
        """Append many Message records to the open chunk at once (what add_message does, vectorised).

        Uses the mcap Writer's chunk builder and statistics; returns False (nothing written) if
        this mcap version does not have them, and the caller falls back to add_message.
        """
        w = self._w
        cb = getattr(w, "_Writer__chunk_builder", None)
        st = getattr(w, "_Writer__statistics", None)
        fin = getattr(w, "_Writer__maybe_finalize_chunk", None)
        if cb is None or st is None or fin is None or not hasattr(cb, "record_writer"):
            return False
        m = len(datas)
        lens = np.fromiter(map(len, datas), np.int64, m)
        log = np.asarray(log_ns, dtype=np.int64)
        hdr = np.empty(m, _MSG_HDR)
        hdr["op"] = _MSG_OPCODE
        hdr["len"] = lens + (_MSG_HDR.itemsize - 9)
        hdr["ch"] = cid
        hdr["seq"] = (seq0 + np.arange(m)) % (1 << 32)
        hdr["log"] = log
        hdr["pub"] = log
        hb = hdr.tobytes()
        step = _MSG_HDR.itemsize
        parts = [b""] * (2 * m)
        parts[0::2] = [hb[i:i + step] for i in range(0, step * m, step)]
        parts[1::2] = datas
        base = cb.record_writer.count
        offs = base + np.concatenate(([0], np.cumsum(lens + step)[:-1]))
        cb.record_writer.write(b"".join(parts))
        idx = cb.message_indices.get(cid)
        if idx is None:
            idx = cb.message_indices[cid] = MessageIndex(channel_id=cid, records=[])
        lo, hi = int(log.min()), int(log.max())
        idx.records.extend(zip(log.tolist(), offs.tolist()))
        cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += m
        st.message_start_time = lo if st.message_count == 0 else min(st.message_start_time, lo)
        st.message_end_time = max(st.message_end_time, hi)
        st.channel_message_counts[cid] += m
        st.message_count += m
        fin()
        return True

    def periods(self, n0: int, ns0: int, T_ns: int, k0: int, rec, ys, us, estop: bool = False) -> None:
        """One state, cmd and telemetry message per period; rec rows carry the record fields."""
        m = len(rec)
        if not m:
            return
        was = gc.isenabled()
        gc.disable()  # many short-lived tuples and bytes, no cycles: the collector only costs time here
        try:
            self._periods(n0, ns0, T_ns, k0, rec, ys, us, estop)
        finally:
            if was:
                gc.enable()

    def _periods(self, n0, ns0, T_ns, k0, rec, ys, us, estop):
        m = len(rec)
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


def _slot_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


def _child_main(stdin, stdout) -> int:
    """The writer process: (op, args) items from stdin until None (or the end of stdin: the loop is gone, the
    file is finished with what came); acks freed slots and the counts on stdout."""
    _op, args, kw = pickle.load(stdin)
    rec = McapRecorder(*args, **kw)
    maps = {}
    try:
        while True:
            try:
                item = pickle.load(stdin)
            except EOFError:  # the loop process ended without closing: finish the file all the same
                break
            if item is None:
                break
            op, a = item
            if op == "periods_slot":
                slot, fname, nbytes, shapes, rest = a
                mm = maps.get(fname)
                if mm is None:
                    mm = maps[fname] = np.memmap(fname, dtype=np.float64, mode="r", shape=(nbytes // 8,))
                arrs, off = [], 0
                for r, c in shapes:
                    arrs.append(np.asarray(mm[off:off + r * c]).reshape(r, c))
                    off += r * c
                n0, ns0, T_ns, k0, estop = rest
                rec.periods(n0, ns0, T_ns, k0, *arrs, estop)
                stdout.write(f"F {slot}\n".encode())
                stdout.flush()
            else:
                getattr(rec, op)(*a)
    finally:
        rec.close()
        stdout.write(b"C " + json.dumps(rec.counts).encode() + b"\n")
        stdout.flush()
    return 0


class BackgroundRecorder:
    """McapRecorder's interface, executed by a child process; the loop only copies its arrays.

    Per-period arrays go through memory-mapped slots (files in /dev/shm): the loop copies a
    chunk into a free slot and sends the slot number; the child encodes and writes it and
    hands the slot back. ``slots`` bounds the memory: when the writer falls that far behind,
    the loop waits for it (``waited_s`` says how long in total). Other messages are pickled.
    """

    def __init__(self, path, robot: str = "sim", kind: str = schema.KIND_SIMULATION, record_fields=(),
                 compression: str = "zstd", slots: int = 8, extra_meta=None):
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSION)}, got {compression!r}")
        kw = dict(robot=robot, kind=kind, record_fields=tuple(record_fields), compression=compression,
                  extra_meta=extra_meta)
        self.path = str(path)
        # lowest priority from the first instruction on (imports included): the loop comes first. A Ctrl-C or
        # SIGTERM to the process group is the loop's to handle: the writer finishes the file when its input ends
        boot = ("import os, runpy, signal; os.nice(19); signal.signal(signal.SIGINT, signal.SIG_IGN); "
                "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                "runpy.run_module('snakevhc.app.record.writer', run_name='__main__')")
        self._proc = subprocess.Popen([sys.executable, "-c", boot], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._out = self._proc.stdin
        pickle.dump(("init", (self.path,), kw), self._out, protocol=5)
        self._out.flush()
        self._nslots = max(1, int(slots))
        self._slots = []          # (file name, memmap, bytes)
        self._free: queue.Queue = queue.Queue()
        self._counts_line = None
        self._acks = threading.Thread(target=self._read_acks, daemon=True, name="snakevhc-recorder-acks")
        self._acks.start()
        self.counts = None
        self.waited_s = 0.0
        self.close_wait_s = 0.0
        self.closed = False

    def _read_acks(self):
        for line in self._proc.stdout:
            if line.startswith(b"F "):
                self._free.put(int(line[2:]))
            elif line.startswith(b"C "):
                self._counts_line = line[2:]
        self._free.put(None)  # the child is gone

    def _send(self, item):
        if self._proc.poll() is not None:
            raise RuntimeError(f"the recorder of {self.path} stopped (exit code {self._proc.returncode})")
        try:
            pickle.dump(item, self._out, protocol=5)
            self._out.flush()
        except (BrokenPipeError, OSError) as exc:
            raise RuntimeError(f"the recorder of {self.path} stopped: {exc}") from None

    def _slot(self, nbytes):
        """A free slot of at least nbytes (a new one while fewer than ``slots`` exist), or None."""
        try:
            i = self._free.get_nowait()
        except queue.Empty:
            if len(self._slots) < self._nslots:
                fd, fname = tempfile.mkstemp(prefix="snakevhc-rec-", dir=_slot_dir())
                os.ftruncate(fd, nbytes)
                os.close(fd)
                self._slots.append((fname, np.memmap(fname, dtype=np.float64, mode="r+", shape=(nbytes // 8,)),
                                    nbytes))
                return len(self._slots) - 1
            t0 = time.perf_counter()
            i = self._free.get()
            self.waited_s += time.perf_counter() - t0
        if i is None:
            raise RuntimeError(f"the recorder of {self.path} stopped (exit code {self._proc.poll()})")
        if self._slots[i][2] < nbytes:
            self._free.put(i)
            return None
        return i

    def periods(self, n0, ns0, T_ns, k0, rec, ys, us, estop=False):
        arrs = (rec, ys, us)
        nbytes = 8 * sum(a.size for a in arrs)
        i = self._slot(nbytes) if nbytes else None
        if i is None:  # larger than a slot (the robot grew at a reset): pickled
            self._send(("periods", (n0, ns0, T_ns, k0, rec, ys, us, estop)))
            return
        fname, mm, size = self._slots[i]
        off = 0
        for a in arrs:
            mm[off:off + a.size] = a.ravel()
            off += a.size
        self._send(("periods_slot", (i, fname, size, [a.shape for a in arrs], (n0, ns0, T_ns, k0, estop))))

    def message(self, name, log_ns, obj):
        self._send(("message", (name, log_ns, obj)))

    def set_meta(self, **kw):
        self._send(("set_meta_dict", (kw,)))

    def close(self, timeout: float | None = None) -> None:
        """Finish the file (waits for the writer to write everything queued)."""
        if self.closed:
            return
        self.closed = True
        t0 = time.perf_counter()
        try:
            pickle.dump(None, self._out, protocol=5)
            self._out.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise TimeoutError(f"the recorder of {self.path} did not finish within {timeout} s") from None
        finally:
            self._acks.join(5.0)
            for fname, _mm, _n in self._slots:
                try:
                    os.unlink(fname)
                except OSError:
                    pass
            self.close_wait_s = time.perf_counter() - t0
        if self._proc.returncode != 0:
            raise RuntimeError(f"the recorder of {self.path} failed (exit code {self._proc.returncode})")
        self.counts = json.loads((self._counts_line or b"null").decode())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


if __name__ == "__main__":
    sys.exit(_child_main(sys.stdin.buffer, sys.stdout.buffer))
