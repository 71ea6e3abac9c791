"""Linear reading of an MCAP file that may be truncated or damaged, keeping every intact message.

The indexed reader needs the summary at the end of the file; an interrupted recording has none
and a truncated file loses its last chunk as a whole. This scanner walks the records from the
start instead, descends into chunks (also into the readable part of a cut-off uncompressed chunk)
and stops at the first record that does not parse, reporting where.
"""

from __future__ import annotations

import io
import struct
import zlib

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema

MAGIC = b"\x89MCAP0\r\n"
_CHUNK_FIXED = 8 + 8 + 8 + 4  # start, end, uncompressed size, crc


class Damage(Exception):
    """Where and why reading stopped."""


def _stream(view) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(view)))


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    else:
        raise Damage(f"unknown chunk compression '{chunk.compression}'")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise Damage("chunk checksum mismatch")
    return data


def _partial_chunk(buf, start: int, end: int):
    """Records of a chunk cut off at ``end`` (only uncompressed chunks can be read in part)."""
    pos = start + _CHUNK_FIXED
    if pos + 4 > end:
        return
    (n,) = struct.unpack_from("<I", buf, pos)
    compression = bytes(buf[pos + 4 : pos + 4 + n]).decode(errors="replace")
    pos += 4 + n + 8
    if compression == "" and pos < end:
        yield from records(buf[pos:end], 0, end - pos, inside_chunk=True)


def records(buf, pos: int = 0, end: int | None = None, inside_chunk: bool = False):
    """Schema, Channel and Message records from ``buf[pos:end]``; raises :class:`Damage` where the
    data stops making sense (after yielding everything before it)."""
    end = len(buf) if end is None else end
    while pos < end:
        if pos + 9 > end:
            raise Damage(f"cut off inside a record header at byte {pos}")
        opcode = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body, stop = pos + 9, pos + 9 + length
        if stop > end:
            if opcode == Opcode.CHUNK and not inside_chunk:
                yield from _partial_chunk(buf, body, end)
            raise Damage(f"cut off inside a record (opcode 0x{opcode:02x}) at byte {pos}")
        try:
            if opcode == Opcode.SCHEMA:
                yield Schema.read(_stream(buf[body:stop]))
            elif opcode == Opcode.CHANNEL:
                yield Channel.read(_stream(buf[body:stop]))
            elif opcode == Opcode.MESSAGE:
                yield Message.read(_stream(buf[body:stop]), length)
            elif opcode == Opcode.CHUNK and not inside_chunk:
                inner = _decompress(Chunk.read(_stream(buf[body:stop])))
                yield from records(memoryview(inner), 0, len(inner), inside_chunk=True)
            elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                return
            elif opcode == 0 or opcode > Opcode.SUMMARY_OFFSET:
                raise Damage(f"invalid record opcode 0x{opcode:02x} at byte {pos}")
        except Damage:
            raise
        except Exception as exc:
            raise Damage(f"unreadable record (opcode 0x{opcode:02x}) at byte {pos}: {exc}") from exc
        pos = stop


def scan_file(path) -> tuple[dict, dict, list, str | None]:
    """(schemas {id: Schema}, channels {id: Channel}, [(channel id, log time, data)], damage or None)."""
    data = memoryview(open(path, "rb").read())
    schemas, channels, messages = {}, {}, []
    if bytes(data[:8]) != MAGIC:
        raise Damage("not an MCAP file (bad magic)")
    try:
        for rec in records(data, 8):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message) and rec.channel_id in channels:
                messages.append((rec.channel_id, rec.log_time, bytes(rec.data)))
    except Damage as exc:
        return schemas, channels, messages, str(exc)
    return schemas, channels, messages, None
