"""rosbag2 MCAP recordings, read record by record (pure; no rclpy).

read_messages() streams (topic, log time, type, CDR bytes) from the MCAP files of bags (a bag
directory, a folder of split parts, or .mcap files), record by record, so a recording larger
than memory converts; it tolerates a file cut short by a killed recorder (the complete chunks
are read, a warning names what was lost). The one reading path of every consumer: the
dataset builder, the step replay of `gyre viz`, the benchmarks.
"""
from __future__ import annotations

import functools
import os
import pathlib
import struct
import warnings
import zlib
from typing import Iterable, Iterator, NamedTuple

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore

from gyre_agent.contract import topics

MAGIC = b'\x89MCAP0\r\n'


@functools.lru_cache(maxsize=1)
def typestore():
    """The Jazzy message types (built once per process: rosbags generates code for them)."""
    return get_typestore(Stores.ROS2_JAZZY)


class CrcMcapWriter(McapWriter):
    """rosbags' MCAP writer, but every chunk carries the CRC of its records (rosbags writes
    0, "not computed"), so a reader finds corrupt bytes instead of decoding them."""

    def close_chunk(self) -> None:
        records = self.chunk.bio.getvalue()
        start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        # the chunk record starts at `start`: opcode, length, start and end time, size, CRC
        self.bio.seek(start + 1 + 8 + 24)
        self.bio.write(struct.pack('<I', zlib.crc32(records)))
        self.bio.seek(end)


ROS_DISTRO = 'jazzy'
"""What metadata.yaml says recorded the bag (rosbags writes its own name there)."""
COMPRESSIONS = ('none', 'zstd')
"""MCAP chunk compression: none, or zstd per chunk (rosbag2's mcap storage presets do the
same), which any MCAP reader decompresses."""


class BagWriter(Writer):
    """rosbags' Writer of a rosbag2 directory that says it is a Jazzy bag (ros_distro) and
    writes each contract topic's offered QoS (offered_qos), so that `ros2 bag play` publishes
    the latched topics as transient local, as the simulator does."""

    def close(self) -> None:
        super().close()
        text = self.metapath.read_text()
        self.metapath.write_text(text.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}'))


def offered_qos(topic: str) -> list[Qos]:
    """The QoS the simulator offers on a contract topic (its name with or without a
    namespace), as rosbag2 records it; [] for a topic the contract does not have."""
    parts = topic.strip('/').split('/')
    table = topics.table()
    for name in (topic, '/'.join(parts[-2:]), parts[-1]):  # namespaced: the last parts
        if name not in table:
            continue
        spec = table[name].qos
        zero = QosTime(0, 0)
        return [Qos(QosHistory.KEEP_LAST, spec.depth,
                    QosReliability.RELIABLE if spec.reliable else QosReliability.BEST_EFFORT,
                    QosDurability.TRANSIENT_LOCAL if spec.transient_local
                    else QosDurability.VOLATILE,
                    zero, zero, QosLiveliness.AUTOMATIC, zero, False)]
    return []


def open_writer(path: pathlib.Path, compression: str = 'none') -> Writer:
    """An open BagWriter of a new bag directory (MCAP storage, rosbag2 version 9) whose
    chunks carry CRCs, compressed with zstd per chunk when asked."""
    if compression not in COMPRESSIONS:
        raise ValueError(f'compression {compression!r} is not one of {COMPRESSIONS}')
    writer = BagWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == 'zstd':
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    storage = getattr(writer, 'storage', None)
    if type(storage) is McapWriter:
        storage.__class__ = CrcMcapWriter
    return writer


class BagError(ValueError):
    """A recording that cannot be converted, naming the file and the reason."""


class BagMessage(NamedTuple):
    topic: str
    log_ns: int
    msgtype: str
    data: bytes


def bag_files(paths: Iterable[str | pathlib.Path]) -> list[pathlib.Path]:
    """MCAP files of bags (a bag dir, a folder of split parts, or .mcap files), in order."""
    out: list[pathlib.Path] = []
    for p in map(pathlib.Path, paths):
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            files = sorted(p.rglob('*.mcap'))
            if not files:
                raise BagError(f'{p}: no .mcap file in this directory (sqlite3 bags are not '
                               f'supported; record with -s mcap)')
            out.extend(files)
        else:
            raise BagError(f'{p}: no such bag')
    return out


def _u16(b, o):
    return struct.unpack_from('<H', b, o)[0], o + 2


def _u32(b, o):
    return struct.unpack_from('<I', b, o)[0], o + 4


def _u64(b, o):
    return struct.unpack_from('<Q', b, o)[0], o + 8


def _str(b, o):
    n, o = _u32(b, o)
    if o + n > len(b):
        raise struct.error(f'a string of {n} bytes overruns its record')
    return bytes(b[o:o + n]).decode(), o + n


MAX_CHUNK = 128 * 2**20
"""The largest decompressed chunk a reader accepts (writers make chunks of about 1 MiB): a
small file whose chunk header claims more is refused before anything is inflated."""


def _decompress(kind: str, data: bytes, size: int, path, at: int) -> bytes:
    """A chunk's records, inflated to at most its declared size (and MAX_CHUNK): a chunk
    that would inflate further is refused, not decompressed to the end."""
    if not 0 <= size <= MAX_CHUNK:
        raise BagError(f'{path}: chunk at byte {at} declares {size} bytes uncompressed, more '
                       f'than the {MAX_CHUNK} a reader accepts')
    try:
        if kind == '':
            out = data
        elif kind == 'zstd':
            try:
                from compression import zstd  # type: ignore[import-not-found]
            except ImportError:
                from backports import zstd  # type: ignore[no-redef]
            out = zstd.ZstdDecompressor().decompress(data, max_length=size + 1)
        elif kind == 'lz4':
            from lz4.frame import LZ4FrameDecompressor
            out = LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        else:
            raise BagError(f'{path}: unsupported chunk compression {kind!r} (chunk at byte '
                           f'{at})')
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001 - each codec raises its own types
        raise BagError(f'{path}: chunk at byte {at} does not decompress ({kind}: '
                       f'{type(e).__name__})') from None
    if len(out) != size:
        more = 'more than ' if len(out) > size else ''
        raise BagError(f'{path}: chunk at byte {at} inflates to {more}'
                       f'{len(out)} bytes, its header says {size}')
    return out


def _chunk_records(body: bytes, path, at: int) -> bytes:
    """The records of a chunk record's body, decompressed and checked against the chunk's
    CRC (0: the writer computed none)."""
    try:
        o = 16
        usize, o = _u64(body, o)
        crc, o = _u32(body, o)
        comp, o = _str(body, o)
        n, o = _u64(body, o)
    except (struct.error, UnicodeDecodeError) as e:
        raise BagError(f'{path}: corrupt chunk header at byte {at} ({e})') from None
    if o + n > len(body):
        raise BagError(f'{path}: chunk at byte {at} claims {n} record bytes, holds '
                       f'{len(body) - o}')
    records = _decompress(comp, bytes(body[o:o + n]), usize, path, at)
    if crc and zlib.crc32(records) != crc:
        raise BagError(f'{path}: chunk at byte {at} fails its CRC check (corrupt bytes)')
    return records


def read_mcap(path: pathlib.Path) -> Iterator[BagMessage]:
    """Messages of one MCAP file in file order. A file cut short (a killed recorder) is read
    up to its last complete record, with a warning; a corrupt one (a record longer than the
    file, a chunk that fails its CRC, malformed records) raises BagError naming the file."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, 'rb') as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(8)
        if head != MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic {head!r})')
        while True:
            at = f.tell()
            hdr = f.read(9)
            if len(hdr) == 0:
                warnings.warn(f'{path}: file ends without an MCAP footer (recorder killed?); '
                              f'read all complete records', stacklevel=2)
                return
            if len(hdr) < 9:
                warnings.warn(f'{path}: truncated record header at the end: lost the '
                              f'unfinished chunk (messages after the last complete one)',
                              stacklevel=2)
                return
            op, length = hdr[0], struct.unpack_from('<Q', hdr, 1)[0]
            if op == 0x02:  # footer: the end
                return
            if length > size:
                raise BagError(f'{path}: record at byte {at} (opcode {op:#x}) claims {length} '
                               f'bytes, more than the whole file ({size}): corrupt')
            body = f.read(length)
            if len(body) < length:
                warnings.warn(f'{path}: truncated record (opcode {op:#x}, {len(body)} of '
                              f'{length} bytes): lost the unfinished chunk', stacklevel=2)
                return
            if op == 0x06:  # chunk
                yield from _records(_chunk_records(body, path, at), schemas, channels, path)
            elif op in (0x03, 0x04, 0x05):
                yield from _records(hdr + body, schemas, channels, path)


_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<BQHIQ')  # opcode, length, channel, sequence, log time


def _records(buf: bytes, schemas, channels, path) -> Iterator[BagMessage]:
    o, size = 0, len(buf)
    record, message = _RECORD.unpack_from, _MESSAGE.unpack_from
    routes: dict[int, tuple[str, str]] = {}
    while o + 9 <= size:
        if buf[o] == 0x05 and o + 31 <= size:  # a message: most records, one unpack
            _, length, cid, _, log_ns = message(buf, o)
            e = o + 9 + length
            if e > size or length < 22:
                raise BagError(f'{path}: corrupt chunk (message record of {length} bytes)')
            try:
                topic, msgtype = routes[cid]
            except KeyError:
                if cid not in channels:
                    raise BagError(f'{path}: message on unknown channel {cid}') from None
                topic, msgtype = routes[cid] = channels[cid]
            yield BagMessage(topic, log_ns, msgtype, buf[o + 31:e])
            o = e
            continue
        op, length = record(buf, o)
        s = o + 9
        e = s + length
        if e > size:
            raise BagError(f'{path}: corrupt chunk (record overruns it)')
        try:
            if op == 0x03:
                sid, p = _u16(buf, s)
                name, p = _str(buf, p)
                schemas[sid] = name
            elif op == 0x04:
                cid, p = _u16(buf, s)
                sid, p = _u16(buf, p)
                topic, p = _str(buf, p)
                channels[cid] = (topic, schemas.get(sid, ''))
                routes.pop(cid, None)
        except (struct.error, UnicodeDecodeError) as err:
            raise BagError(f'{path}: corrupt {"schema" if op == 3 else "channel"} record '
                           f'({err})') from None
        if op == 0x05:  # shorter than its fixed fields
            raise BagError(f'{path}: corrupt chunk (message record of {length} bytes)')
        o = e


def read_messages(paths: Iterable[str | pathlib.Path]) -> Iterator[BagMessage]:
    for path in bag_files(paths):
        yield from read_mcap(path)
