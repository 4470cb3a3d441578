"""The MCAP container: a streaming scan of the records of a file into per-channel arrays.

The file is read in one pass, as a stream: top-level records are taken from a bounded buffer,
each chunk is decompressed, scanned and dropped, and only the decoded arrays are kept
(messages are decoded by :mod:`~loadid_cli.io.decode_cdr` or
:mod:`~loadid_cli.io.decode_json`). The scan knows nothing of arms or roles; the MCAP reader
(:mod:`loadid_cli.io.mcap`) and ``inspect`` build on it.

Damage
------
Every length field (of a record, a string, a chunk, a message index) is checked against the
bytes that exist, in the file or in the decompressed chunk, before it is used: a length that
runs past the end is damage. What lies before the damage is kept and a warning says where it
starts; nothing is ever allocated by a declared length.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._parallel import ordered_map
from ..errors import DataFormatError
from .decode_cdr import decode_cdr, gather
from .decode_json import decode_json
from .messages import SUPPORTED_TYPES, normalise_type, printable

__all__ = ["MAGIC", "ChannelData", "McapScan", "Sink", "scan_mcap", "iter_parts",
           "concat_fields", "merge_channels"]

MAGIC = b"\x89MCAP0\r\n"
_BLOCK = 8 << 20  # bytes read at a time from the file
_BATCH = 16 << 20  # decompressed bytes of indexed chunks decoded together
_REC = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_CHUNK_HEAD = struct.Struct("<QQQI")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_DATA_END = 7, 15
_OP_STATISTICS = 11  # summary: its first field is the file's message count (uint64)
# a Message record: opcode (1) + length (8), then channel id (2), sequence (4), log time (8),
# publish time (8); its payload follows
_MSG_HEAD = 22
_REC_HEAD = 9


#: ``sink(channel, log_time, part) -> (log_time, part) or None`` (see :func:`scan_mcap`)
Sink = Callable[["ChannelData", np.ndarray, "dict[str, np.ndarray] | None"],
                "tuple[np.ndarray, dict[str, np.ndarray] | None] | None"]


def _file_order(parts: list[np.ndarray]) -> np.ndarray:
    """One channel's message offsets (from its index records), ascending, as int64."""
    off = (np.concatenate(parts) if len(parts) > 1 else parts[0]).astype(np.int64)
    if off.size > 1 and np.any(off[1:] < off[:-1]):
        off = np.sort(off, kind="stable")
    return off


class _Damaged(Exception):
    """A length field inside a record runs past the record's end."""


def _string(buf: bytes, p: int, end: int) -> tuple[str, int]:
    """The MCAP string at ``buf[p]`` (uint32 length, bytes) that must end by ``end``."""
    if p + 4 > end:
        raise _Damaged
    n = _U32.unpack_from(buf, p)[0]
    if p + 4 + n > end:
        raise _Damaged
    return printable(bytes(buf[p + 4:p + 4 + n]).decode("utf-8", "replace")), p + 4 + n


@dataclass
class ChannelData:
    """What one channel of the file gave.

    Attributes
    ----------
    id, topic, schema, encoding
        From the Channel and Schema records; ``schema`` is the normalised type name.
    count : int
        Messages seen.
    log_time : ndarray of int64
        MCAP log time of each message (ns).
    fields : dict of str to ndarray
        Decoded arrays (see :func:`decode_cdr`), empty when the channel was not decoded.
    """

    id: int
    topic: str
    schema: str
    encoding: str
    count: int = 0
    log_time: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    _parts: list = field(default_factory=list, repr=False)
    _times: list = field(default_factory=list, repr=False)


@dataclass
class McapScan:
    """The result of :func:`scan_mcap`: channels by topic, the damage found, and counts."""

    path: str
    channels: dict[str, ChannelData]
    messages: int
    warnings: list[str]
    truncated_at: int | None = None
    crc_errors: int = 0
    #: the channel ids joined into each topic, in the order of their messages in ``fields``
    channel_ids: dict[str, list[int]] = field(default_factory=dict)


class _Scanner:
    """One pass over the records of a file (see the module docstring for the damage rules)."""

    def __init__(self, path: Path, decode: Callable[[str, str], bool]) -> None:
        self.path = path
        self.src = str(path)
        self.decode_wanted = decode
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, ChannelData] = {}
        self.messages = 0
        self.warnings: list[str] = []
        self.crc_errors = 0
        self.truncated_at: int | None = None
        self.footer = False
        self.summary_messages: int | None = None  # the Statistics record's message count
        self._pending: tuple[bytes, int] | None = None
        self._pending_index: list[bytes] = []
        self.crc = 0
        self._crc_from = 0
        self.base = 0
        self.buf = b""
        self.file_size = 0
        self._chunk_at: int | None = None  # file offset of the chunk being scanned
        # indexed chunks whose messages wait to be decoded together (see _flush_batch)
        self._batch: list[tuple[bytes, dict[int, np.ndarray]]] = []
        self._batch_bytes = 0
        self._arena = bytearray()
        # batches are decoded by one worker thread while this one reads, decompresses and
        # checks the next chunks (zstd, crc32, file reads and numpy gathers release the GIL)
        self._pool: ThreadPoolExecutor | None = None
        self._decoding: Future | None = None
        self.sync_steps = False  # steps() yields only once the batches before are decoded
        #: ``sink(info, log_time, part)`` sees each decoded part (None for a channel not
        #: decoded) and returns what the channel keeps of it, ``(log_time, part)``, or None
        self.sink: Sink | None = None

    def _where(self, rec: int, in_chunk: bool) -> str:
        if in_chunk and self._chunk_at is not None:
            return f"byte {rec} of the chunk at byte {self._chunk_at}"
        return f"byte {self.base + rec}"

    # -- records other than messages ----------------------------------------------------------
    def _schema(self, buf: bytes, p: int, end: int) -> None:
        if p + 2 > end:
            raise _Damaged
        sid = _U16.unpack_from(buf, p)[0]
        name, p = _string(buf, p + 2, end)
        enc, _ = _string(buf, p, end)
        self.schemas[sid] = (normalise_type(name), enc)

    def _channel(self, buf: bytes, p: int, end: int) -> None:
        if p + 4 > end:
            raise _Damaged
        cid, sid = struct.unpack_from("<HH", buf, p)
        topic, p = _string(buf, p + 4, end)
        enc, _ = _string(buf, p, end)
        if cid not in self.channels:
            schema = self.schemas.get(sid, ("", ""))[0] if sid else ""
            self.channels[cid] = ChannelData(id=cid, topic=topic, schema=schema, encoding=enc)

    def _definition(self, op: int, buf: bytes, body: int, length: int, rec: int,
                    in_chunk: bool) -> None:
        """A Schema or Channel record; one whose strings run past its end is skipped."""
        self._flush_batch(wait=True)  # the messages before it: decoded with the channels then known
        try:
            (self._schema if op == _OP_SCHEMA else self._channel)(buf, body, body + length)
        except _Damaged:
            kind = "Schema" if op == _OP_SCHEMA else "Channel"
            self.warnings.append(
                f"{self.src}: the {kind} record at {self._where(rec, in_chunk)} declares a "
                "string longer than the record; it was skipped"
            )

    def _data_end(self, buf: bytes, body: int, length: int, rec: int) -> None:
        self.crc = zlib.crc32(memoryview(buf)[self._crc_from:rec], self.crc)
        self._crc_from = rec
        stored = _U32.unpack_from(buf, body)[0] if length >= 4 else 0
        if stored and stored != self.crc:
            self.crc_errors += 1
            self.warnings.append(
                f"{self.src}: data section CRC mismatch (stored {stored:#010x}, computed "
                f"{self.crc:#010x}); some bytes before offset {self.base + rec} are damaged"
            )

    def _other(self, op: int, buf: bytes, body: int, length: int, rec: int,
               in_chunk: bool) -> bool:
        """Handle a non-message record; True stops the scan (footer)."""
        if not in_chunk:
            if op == _OP_MESSAGE_INDEX and self._pending is not None:
                self._pending_index.append(bytes(buf[body:body + length]))
                return False
            if self._pending is not None:
                self._flush_chunk()
        if op in (_OP_SCHEMA, _OP_CHANNEL):
            self._definition(op, buf, body, length, rec, in_chunk)
        elif in_chunk:
            return False
        elif op == _OP_CHUNK:
            raw = self._chunk_data(buf, body, length, rec, partial=False)
            if raw is not None:
                # its message indexes follow; wait for them
                self._pending, self._pending_index = (raw, self.base + rec), []
        elif op == _OP_DATA_END:
            self._data_end(buf, body, length, rec)
        elif op == _OP_STATISTICS and length >= 8:
            self.summary_messages = struct.unpack_from("<Q", buf, body)[0]
        elif op == _OP_FOOTER:
            self.footer = True
            return True
        return False

    # -- chunks ---------------------------------------------------------------------------------
    def _chunk_head(self, buf: bytes, body: int, end: int) -> tuple[int, int, str, int, int]:
        """``(usize, ucrc, compression, records start, records length)`` of a Chunk record."""
        if body + _CHUNK_HEAD.size > end:
            raise _Damaged
        _, _, usize, ucrc = _CHUNK_HEAD.unpack_from(buf, body)
        compression, p = _string(buf, body + _CHUNK_HEAD.size, end)
        if p + 8 > end:
            raise _Damaged
        rlen = struct.unpack_from("<Q", buf, p)[0]
        return usize, ucrc, compression, p + 8, rlen

    def _chunk_data(self, buf: bytes, body: int, length: int, rec: int,
                    partial: bool) -> bytes | None:
        """The decompressed records of one chunk, or None (with a warning) if damaged."""
        where = self.base + rec
        end = min(body + length, len(buf))
        try:
            usize, ucrc, compression, p, rlen = self._chunk_head(buf, body, end)
            if not partial and p + rlen > end:
                raise _Damaged
        except _Damaged:
            self.crc_errors += 1
            self.warnings.append(
                f"{self.src}: the chunk at byte {where} has a damaged header (a length that "
                "runs past the chunk); its messages were skipped"
            )
            return None
        data = memoryview(buf)[p:min(p + rlen, end)]
        try:
            raw = _decompress(compression, data, usize, partial)
        except DataFormatError:
            raise
        except Exception as err:  # a damaged compressed stream
            self.warnings.append(
                f"{self.src}: chunk at byte {where} cannot be decompressed ({err}); its "
                "messages were skipped"
            )
            self.crc_errors += 1
            return None
        if not partial and ucrc and zlib.crc32(raw) != ucrc:
            self.crc_errors += 1
            self.warnings.append(
                f"{self.src}: CRC error in the chunk at byte {where} (stored {ucrc:#010x}, "
                f"computed {zlib.crc32(raw):#010x}); its messages were skipped"
            )
            return None
        return raw

    def _chunk(self, buf: bytes, body: int, length: int, rec: int, partial: bool = False) -> int:
        """Decompress and scan one chunk now; returns the messages it gave."""
        self._flush_batch(wait=True)
        raw = self._chunk_data(buf, body, length, rec, partial)
        if raw is None:
            return 0
        before = self.messages
        self._chunk_at = self.base + rec
        end = self._scan(raw, 0, len(raw), in_chunk=True)
        self._chunk_at = None
        if end < len(raw) and not partial:
            self._damaged_chunk(self.base + rec, end)
        return self.messages - before

    def _damaged_chunk(self, where: int, at: int) -> None:
        self.warnings.append(
            f"{self.src}: the chunk at byte {where} has a damaged record at its byte {at}; "
            "the rest of the chunk was skipped"
        )

    @staticmethod
    def _index_offsets(index: list[bytes]
                       ) -> tuple[np.ndarray, np.ndarray, dict[int, list[np.ndarray]]]:
        """Message offsets and their channel ids from the Message Index records of a chunk.

        Returns the offsets in file order with their channels, and the offsets of each
        channel as its records list them (a record holds one channel's messages).
        """
        offs, chans = [], []
        by_channel: dict[int, list[np.ndarray]] = {}
        for rec in index:
            if len(rec) < 6:
                continue
            ch = _U16.unpack_from(rec, 0)[0]
            n = _U32.unpack_from(rec, 2)[0]
            pairs = np.frombuffer(rec, dtype="<u8", count=min(n, len(rec) - 6) // 8, offset=6)
            offs.append(pairs[1::2])
            chans.append(np.full(pairs[1::2].size, ch, dtype=np.int64))
            by_channel.setdefault(ch, []).append(pairs[1::2])
        if not offs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), {}
        off = np.concatenate(offs)
        chan = np.concatenate(chans)
        order = np.argsort(off, kind="stable")
        return off[order], chan[order], by_channel

    @staticmethod
    def _index_agrees(u8: np.ndarray, off: np.ndarray, chan: np.ndarray) -> np.ndarray | None:
        """The end of each indexed message when the bytes confirm the index, else None."""
        size = u8.size
        # compare as unsigned first: a damaged offset may not fit in int64
        if off.size == 0 or off[-1] > size - (_REC_HEAD + _MSG_HEAD):
            return None
        off = off.astype(np.int64)
        length = gather(u8, off + 1, 8).view("<u8").ravel()
        if not np.all((length >= _MSG_HEAD) & (length <= size)):
            return None
        ends = off + _REC_HEAD + length.astype(np.int64)
        cid = gather(u8, off + _REC_HEAD, 2).view("<u2").ravel()
        ok = (np.all(u8[off] == _OP_MESSAGE) and np.all(cid == chan) and ends[-1] <= size
              and np.all(ends[:-1] <= off[1:]))
        return ends if ok else None

    def _flush_chunk(self) -> None:
        """Decode the pending chunk, locating its messages with its message indexes.

        Notes
        -----
        A Message Index lists the offset of every message of one channel in the chunk, so
        the records are found with numpy instead of walking them one by one. The index is
        trusted only where the bytes agree: each offset must hold a message record of that
        channel, the records must not overlap, and the bytes between them are walked as
        usual (which also finds any message that the index left out).
        """
        raw, where = self._pending
        index, self._pending, self._pending_index = self._pending_index, None, []
        self._chunk_at = where
        try:
            self._scan_indexed(raw, where, index)
        finally:
            self._chunk_at = None

    def _scan_indexed(self, raw: bytes, where: int, index: list[bytes]) -> None:
        size = len(raw)
        off, chan, by_channel = self._index_offsets(index)
        u8 = np.frombuffer(raw, dtype=np.uint8)
        ends = self._index_agrees(u8, off, chan) if off.size else None
        if ends is None:
            end = self._scan(raw, 0, size, in_chunk=True)
            if end < size:
                self._damaged_chunk(where, end)
            return
        off = off.astype(np.int64)
        # walk what lies between the indexed messages (schemas, channels, ...)
        starts = np.concatenate([[0], ends])
        stops = np.concatenate([off, [size]])
        for a, b in zip(starts[starts < stops].tolist(), stops[starts < stops].tolist(),
                        strict=True):
            if self._scan(raw, a, b, in_chunk=True) != b:
                self._damaged_chunk(where, a)
                return
        # each channel's offsets in file order: from its own records (one selection per
        # channel of the whole chunk's offsets costs more than the rest of the indexing)
        self._batch.append((raw, {ch: _file_order(parts)
                                  for ch, parts in sorted(by_channel.items())}))
        self._batch_bytes += size
        if self._batch_bytes >= _BATCH:
            self._flush_batch()

    def _flush_batch(self, wait: bool = False) -> None:
        """Decode the batched chunks at once: one buffer, one decode per channel.

        Notes
        -----
        Decoding costs a fixed overhead per call (tens of numpy calls per channel) besides
        the work per message; a chunk of ``ros2 bag record`` holds about 1 MiB, a few thousand
        messages, so the chunks are joined into batches of :data:`_BATCH` bytes first. The
        messages of each channel stay in file order: one batch at a time is decoded, by the
        worker thread, in the order of the batches; ``wait`` returns once it is decoded (and
        raises its error, if any).
        """
        if self._batch:
            batch, self._batch, self._batch_bytes = self._batch, [], 0
            self._wait()
            if self._pool is None:
                self._decode_batch(batch)
            else:
                self._decoding = self._pool.submit(self._decode_batch, batch)
        if wait:
            self._wait()

    def _wait(self) -> None:
        """Wait for the batch being decoded, raising its error."""
        if self._decoding is not None:
            job, self._decoding = self._decoding, None
            job.result()

    def _decode_batch(self, batch: list[tuple[bytes, dict[int, np.ndarray]]]) -> None:
        if len(batch) == 1:
            self._decode_now(*batch[0])
            return
        total = sum(len(raw) for raw, _ in batch)
        if len(self._arena) < total:
            self._arena = bytearray(total)
        base, positions = 0, {}
        for raw, pos in batch:
            for ch, p in pos.items():
                positions.setdefault(ch, []).append(p + base)
            self._arena[base:base + len(raw)] = raw
            base += len(raw)
        # the arena is reused from batch to batch (fresh memory costs its page faults); the
        # decoders copy what they keep, nothing holds a view of it, and one batch at a time
        # is decoded
        self._decode_now(memoryview(self._arena)[:total],
                         {ch: np.concatenate(p) for ch, p in positions.items()})

    # -- the hot loop -------------------------------------------------------------------------
    def _scan(self, buf: bytes, pos: int, end: int, in_chunk: bool) -> int:
        """Scan records in ``buf[pos:end]``; decode the messages found; return where it stopped.

        It stops at the first record that does not fit (more bytes are needed) or after the
        footer.
        """
        positions: dict[int, list[int]] = {}
        unpack, u16 = _REC.unpack_from, _U16.unpack_from
        other = self._other
        while pos + _REC_HEAD <= end:
            op, length = unpack(buf, pos)
            nxt = pos + _REC_HEAD + length
            if nxt > end:
                break
            if op == _OP_MESSAGE:
                if length < _MSG_HEAD:
                    break
                ch = u16(buf, pos + _REC_HEAD)[0]
                lst = positions.get(ch)
                if lst is None:
                    lst = positions[ch] = []
                lst.append(pos)
            elif other(op, buf, pos + _REC_HEAD, length, pos, in_chunk):
                pos = nxt
                break
            pos = nxt
        if positions:
            self._decode(buf, positions)
        return pos

    def _decode(self, buf: bytes | memoryview, positions: dict[int, Any]) -> None:
        """Decode now, after the batches (messages found outside a batch come after them)."""
        self._flush_batch(wait=True)
        self._decode_now(buf, positions)

    def _decode_now(self, buf: bytes | memoryview, positions: dict[int, Any]) -> None:
        u8 = np.frombuffer(buf, dtype=np.uint8)
        for ch, lst in positions.items():
            rec = np.asarray(lst, dtype=np.int64)
            info = self.channels.get(ch)
            if info is None:
                info = self.channels[ch] = ChannelData(id=ch, topic=f"<channel {ch}>",
                                                       schema="", encoding="")
            length = gather(u8, rec + 1, 8).view("<u8").ravel().astype(np.int64)
            body = rec + _REC_HEAD
            times = gather(u8, body + 6, 8).view("<u8").ravel().astype(np.int64)
            info.count += rec.size
            self.messages += rec.size
            part = None
            if self.decode_wanted(info.topic, info.schema):
                part = self._decode_payloads(info, buf, u8, body + _MSG_HEAD,
                                             length - _MSG_HEAD)
                if "message" in part:  # TFMessage: the log time of each transform's message
                    part["log_time"] = times[part.pop("message")]
            if self.sink is not None:
                kept = self.sink(info, times, part)
                if kept is None:
                    continue
                times, part = kept
            info._times.append(times)
            if part is not None:
                info._parts.append(part)

    def _decode_payloads(self, info: ChannelData, buf: bytes, u8: np.ndarray,
                         data_off: np.ndarray, data_len: np.ndarray) -> dict[str, np.ndarray]:
        if info.encoding not in ("json", "cdr"):
            raise DataFormatError(
                f"{self.src}: topic {info.topic} has message encoding {info.encoding!r}; "
                "expected cdr or json"
            )
        try:
            if info.encoding == "json":
                payloads = [bytes(buf[o:o + n]) for o, n in zip(data_off.tolist(),
                                                               data_len.tolist(), strict=True)]
                return decode_json(info.schema, payloads)
            return decode_cdr(info.schema, u8, data_off, data_len)
        except DataFormatError as err:
            raise DataFormatError(
                f"{self.src}: topic {info.topic}: messages cannot be decoded as "
                f"{info.schema} ({err})"
            ) from err

    # -- the file -------------------------------------------------------------------------------
    def run(self) -> None:
        """Scan the whole file."""
        for _ in self.steps():
            pass

    def steps(self) -> Iterator[None]:
        """Scan the file, pausing after each block read (for a streaming reader's sink)."""
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="loadid-mcap")
        try:
            yield from self._steps()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _steps(self) -> Iterator[None]:
        with open(self.path, "rb") as fh:
            self.file_size = os.fstat(fh.fileno()).st_size
            head = fh.read(len(MAGIC))
            if head != MAGIC:
                raise DataFormatError(f"{self.src}: not an MCAP file (no MCAP magic bytes)")
            self.buf = head + fh.read(_BLOCK)
            pos, self.base = len(MAGIC), 0
            while True:
                pos = self._scan(self.buf, pos, len(self.buf), in_chunk=False)
                if self.footer:
                    break
                if self.sync_steps:
                    self._flush_batch(wait=True)
                yield
                need = self._bytes_needed(pos)
                if need is None:  # a record that declares more bytes than the file has
                    self._past_end(fh, pos)
                    break
                more = fh.read(need)
                if not more:
                    if self._pending is not None:
                        self._flush_chunk()
                    self._end_of_file(pos)
                    break
                self.crc = zlib.crc32(memoryview(self.buf)[self._crc_from:pos], self.crc)
                self.base += pos
                self.buf = self.buf[pos:] + more
                pos, self._crc_from = 0, 0
        self._flush_batch(wait=True)
        self.buf = b""

    def _bytes_needed(self, pos: int) -> int | None:
        """Bytes to read for the record at ``pos``; None when it runs past the end of file."""
        rem = len(self.buf) - pos
        if rem < _REC_HEAD:
            return _BLOCK
        length = _REC.unpack_from(self.buf, pos)[1]
        if self.base + pos + _REC_HEAD + length > self.file_size:
            return None
        return max(_BLOCK, _REC_HEAD + length - rem)

    def _past_end(self, fh: Any, pos: int) -> None:
        """The record at ``pos`` declares a length past the end of the file: damage."""
        if self._pending is not None:
            self._flush_chunk()
        op, length = _REC.unpack_from(self.buf, pos)
        if op == _OP_CHUNK:  # read the bytes that do exist, to recover the messages in them
            self.buf = self.buf + fh.read(max(0, self.file_size - self.base - len(self.buf)))
        self._end_of_file(pos, note=f" (a record there declares {length} bytes, more than the "
                                    f"{self.file_size - self.base - pos} left in the file)")

    def _end_of_file(self, pos: int, note: str = "") -> None:
        """The file ended before the footer: recover what a partial chunk holds, and say so."""
        self._flush_batch(wait=True)
        where = self.base + pos
        rem = len(self.buf) - pos
        if rem >= _REC_HEAD:
            op, _ = _REC.unpack_from(self.buf, pos)
            if op == _OP_CHUNK:
                got = self._chunk(self.buf, pos + _REC_HEAD, rem - _REC_HEAD, pos, partial=True)
                note += f" inside a chunk ({got} of its messages recovered)"
        self.truncated_at = where
        self.warnings.append(
            f"{self.src}: file is truncated or damaged at byte {where}{note}; recovered "
            f"{self.messages} complete messages before the damage (the file has no footer, "
            "so no summary was used)"
        )


_PIECE = 1 << 24  # bytes decompressed at a time, so that output grows only with real data


def _zstd(data: bytes, usize: int, partial: bool) -> bytes:
    import zstandard

    if partial:
        return zstandard.ZstdDecompressor().decompressobj().decompress(data)
    try:
        if usize <= _PIECE and zstandard.frame_content_size(data) == usize:
            # one frame that declares the chunk's size (as writers make it): at once,
            # without growing a buffer; anything else takes the piecewise path below
            out = zstandard.ZstdDecompressor().decompress(data)
            if len(out) == usize:
                return out
    except zstandard.ZstdError:
        pass
    out = bytearray()
    with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as r:
        while len(out) <= usize:
            piece = r.read(min(_PIECE, usize + 1 - len(out)))
            if not piece:
                break
            out += piece
    return bytes(out)


def _lz4(data: bytes, usize: int, partial: bool) -> bytes:
    import lz4.frame

    dec = lz4.frame.LZ4FrameDecompressor()
    if partial:
        return dec.decompress(data)
    out = bytearray(dec.decompress(data, max_length=min(_PIECE, usize + 1)))
    while not dec.eof and not dec.needs_input and len(out) <= usize:
        out += dec.decompress(b"", max_length=min(_PIECE, usize + 1 - len(out)))
    return bytes(out)


def _decompress(compression: str, data: memoryview, usize: int, partial: bool) -> bytes:
    """The records of a chunk; never more than its declared size ``usize`` (unless partial).

    A stream that gives more or fewer bytes than declared is damage (``ValueError``).
    """
    if compression == "":
        out = bytes(data)
    elif compression == "zstd":
        out = _zstd(bytes(data), usize, partial)
    elif compression == "lz4":
        out = _lz4(bytes(data), usize, partial)
    else:
        raise DataFormatError(f"chunk compression {compression!r} is not supported (expected "
                              "none, zstd or lz4)")
    if not partial and len(out) != usize:
        raise ValueError(f"it gives {'more' if len(out) > usize else len(out)} bytes, "
                         f"declared {usize}")
    return out


def scan_mcap(path: str | Path, decode: Callable[[str, str], bool] | None = None,
              sink: Sink | None = None) -> McapScan:
    """Read every message of an MCAP file once, decoding the channels that ``decode`` picks.

    Parameters
    ----------
    path : str or Path
    decode : callable, optional
        ``decode(topic, schema) -> bool``; default: every channel of a supported type.
    sink : callable, optional
        ``sink(channel, log_time, part)`` sees every decoded part (a batch of messages of one
        channel, in file order; None when the channel is not decoded) and returns what the
        channel keeps, ``(log_time, part)``, or None to keep nothing (a streaming reader
        keeps the stamps only).

    Returns
    -------
    McapScan
        The channels by topic with their log times and decoded arrays, the total message
        count, and warnings about damage (truncation with the byte offset where it starts,
        CRC errors).

    Raises
    ------
    DataFormatError
        Not an MCAP file, or a channel that cannot be decoded.
    """
    path = Path(path)
    decode = decode or (lambda topic, schema: schema in SUPPORTED_TYPES)
    sc = _Scanner(path, decode)
    sc.sink = sink
    try:
        sc.run()
    except OSError as err:
        raise DataFormatError(f"{path}: cannot be read ({err})") from err
    chans: dict[str, ChannelData] = {}
    ids: dict[str, list[int]] = {}
    warnings = list(sc.warnings)
    if sc.summary_messages is not None and sc.messages < sc.summary_messages and not warnings:
        # the records that held the others were damaged past recognition (e.g. a flipped
        # opcode): say so, the result is partial
        warnings.append(f"{path}: the summary counts {sc.summary_messages} messages but only "
                        f"{sc.messages} could be read; the file is damaged")
    for info in sc.channels.values():
        first = chans.get(info.topic)
        if first is None:
            chans[info.topic] = info
            ids[info.topic] = [info.id]
        elif first.schema == info.schema and first.encoding == info.encoding:
            ids[info.topic].append(info.id)
            # one topic recorded on several channels (e.g. two publishers): one stream
            first._times.extend(info._times)
            first._parts.extend(info._parts)
            first.count += info.count
        else:
            warnings.append(f"{path}: topic {info.topic} appears with two types "
                            f"({first.schema}, {info.schema}); kept the first")
    def joined(info: ChannelData) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
        times = np.concatenate(info._times) if info._times else np.zeros(0, np.int64)
        return times, (concat_fields(info._parts) if info._parts else None)

    infos = list(chans.values())
    # a channel per worker thread: the joins are copies, which release the GIL
    for info, (times, fields) in zip(infos, ordered_map(joined, infos), strict=True):
        info.log_time = times
        if fields is not None:
            info.fields = fields
        info._parts, info._times = [], []
    return McapScan(path=str(path), channels=chans, messages=sc.messages,
                    warnings=warnings, truncated_at=sc.truncated_at,
                    crc_errors=sc.crc_errors, channel_ids=ids)


def iter_parts(path: str | Path, decode: Callable[[str, str], bool]
               ) -> Iterator[tuple[ChannelData, np.ndarray, dict[str, np.ndarray] | None]]:
    """The decoded parts of an MCAP file as they are read: ``(channel, log_time, part)``.

    The same pass as :func:`scan_mcap` (same damage rules and messages, in the same order),
    but nothing is kept: memory stays at a block of the file and a batch of chunks. The
    warnings are those of :func:`scan_mcap` on the same file.

    Raises
    ------
    DataFormatError
        As :func:`scan_mcap`.
    """
    path = Path(path)
    sc = _Scanner(path, decode)
    out: list = []

    def sink(info: ChannelData, times: np.ndarray, part: dict | None) -> None:
        out.append((info, times, part))

    sc.sink = sink
    sc.sync_steps = True
    try:
        for _ in sc.steps():
            yield from out
            out.clear()
    except OSError as err:
        raise DataFormatError(f"{path}: cannot be read ({err})") from err
    yield from out


def concat_fields(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Decoded arrays of several parts of one channel, joined in order."""
    out: dict[str, np.ndarray] = {}
    for key in parts[0]:
        vals = [p[key] for p in parts]
        if vals[0].dtype.kind == "S":
            width = max(v.dtype.itemsize for v in vals)
            vals = [v.astype(f"S{width}", copy=False) for v in vals]
        out[key] = np.concatenate(vals) if len(vals) > 1 else vals[0]
    return out


def merge_channels(scans: list[McapScan], source: str) -> McapScan:
    """One scan of several files of one log (a split bag), their messages in file order.

    Channels of the same topic are joined (the readers sort the stamps afterwards); a topic
    with another type in a later file is left out with a warning.
    """
    chans: dict[str, ChannelData] = {}
    warnings = [w for sc in scans for w in sc.warnings]
    for sc in scans:
        for topic, ch in sc.channels.items():
            first = chans.get(topic)
            if first is None:
                chans[topic] = ChannelData(id=ch.id, topic=topic, schema=ch.schema,
                                           encoding=ch.encoding, count=ch.count,
                                           log_time=ch.log_time, fields=dict(ch.fields))
            elif first.schema != ch.schema:
                warnings.append(f"{source}: topic {topic} appears with two types "
                                f"({first.schema}, {ch.schema}); kept the first")
            else:
                first.count += ch.count
                first.log_time = np.concatenate([first.log_time, ch.log_time])
                if ch.fields:
                    first.fields = concat_fields([p for p in (first.fields, ch.fields) if p])
    return McapScan(path=source, channels=chans, messages=sum(sc.messages for sc in scans),
                    warnings=warnings,
                    truncated_at=next((sc.truncated_at for sc in scans
                                       if sc.truncated_at is not None), None),
                    crc_errors=sum(sc.crc_errors for sc in scans))
