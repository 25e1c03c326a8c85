"""Chunk data read as a stream: decompressed piece by piece, never more than asked for.

A chunk's records are walked with :class:`ChunkStream`: ``read(n)`` returns the next ``n``
bytes of the uncompressed data and ``skip(n)`` steps over ``n`` of them. The decompressor is
fed ``PIECE`` bytes of compressed input at a time and asked for at most what the caller needs,
so a chunk that inflates to gigabytes costs the memory of the largest record read out of it
(which the readers check against their message limit first), not of the chunk. zstd is read with
``zstandard`` (the ``mcap`` library's own decompressor, about twice as fast here as the standard
library's ``compression.zstd`` and its backport) where it is installed.
"""

from __future__ import annotations

import bz2
import os

#: compressed bytes read per step, and the most uncompressed bytes produced per step on a skip
PIECE = 1 << 20
#: bytes read ahead in an uncompressed chunk (small: most of an image is stepped over)
READAHEAD = 1 << 16


class ChunkDataError(ValueError):
    """The chunk's data ends early or does not decompress."""


class _FileRange:
    """``datasize`` bytes at ``datapos`` of the open file ``fd`` as a file to read from."""

    def __init__(self, fd: int, datapos: int, datasize: int) -> None:
        self.fd, self.pos, self.end = fd, datapos, datapos + datasize

    def read(self, n: int = -1) -> bytes:
        n = self.end - self.pos if n < 0 else min(n, self.end - self.pos)
        out = os.pread(self.fd, max(n, 0), self.pos)
        self.pos += len(out)
        return out


def _zstd_reader(fd: int, datapos: int, datasize: int):
    """A ``zstandard`` stream reader of the stored bytes (frames read one after another) and
    the error it raises on bad data, or ``None`` without the ``zstandard`` package."""
    try:
        import zstandard
    except ImportError:
        return None
    reader = zstandard.ZstdDecompressor().stream_reader(
        _FileRange(fd, datapos, datasize), read_size=PIECE, read_across_frames=True)
    return reader, zstandard.ZstdError


def _decompressor(compression: str):
    if compression == "bz2":
        return bz2.BZ2Decompressor()
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.LZ4FrameDecompressor()
    if compression == "zstd":
        try:
            from compression import zstd  # Python 3.14
        except ImportError:
            from backports import zstd
        return zstd.ZstdDecompressor()
    raise ChunkDataError(f"unknown compression {compression!r}")


class ChunkStream:
    """The uncompressed data of one chunk, ``size`` bytes as its header declares, from the
    ``datasize`` stored bytes at ``datapos`` of the open file ``fd`` (``compression``:
    ``none``, ``bz2``, ``lz4`` or ``zstd``; concatenated streams are read one after another)."""

    def __init__(self, fd: int, datapos: int, datasize: int, compression: str,
                 size: int) -> None:
        self.fd = fd
        self.compression = compression or "none"
        self.pos = 0  # position in the uncompressed data
        self.size = size
        self._in_pos, self._in_end = datapos, datapos + datasize
        self._zstd = (_zstd_reader(fd, datapos, datasize) if self.compression == "zstd"
                      else None)
        self._dec = (None if self.compression == "none" or self._zstd is not None
                     else _decompressor(self.compression))
        self._pending = b""  # compressed input not yet given to the decompressor
        self._buf, self._off = b"", 0  # uncompressed bytes after ``pos``: self._buf[self._off:]
        self._ahead = 0  # uncompressed offset just past the buffer

    def _inflate(self, limit: int) -> bytes:
        """Up to ``limit`` (> 0) more uncompressed bytes; ``b""`` at the end of the data."""
        if self._zstd is not None:
            reader, error = self._zstd
            try:
                return reader.read(limit)
            except (error, OSError, ValueError) as err:
                raise ChunkDataError(f"does not decompress ({err})") from err
        while True:
            dec = self._dec
            assert dec is not None  # only a compressed chunk inflates
            if dec.eof:
                rest = dec.unused_data + self._pending
                if not rest and self._in_pos >= self._in_end:
                    return b""
                self._dec = dec = _decompressor(self.compression)
                self._pending = rest
            if dec.needs_input and not self._pending:
                n = min(PIECE, self._in_end - self._in_pos)
                if n <= 0:
                    if dec.eof:
                        return b""
                    raise ChunkDataError("compressed data ends early")
                self._pending = os.pread(self.fd, n, self._in_pos)
                self._in_pos += n
                if len(self._pending) < n:
                    raise ChunkDataError("file ends inside the chunk")
            data, self._pending = (self._pending, b"") if dec.needs_input else (b"", b"")
            try:
                out = dec.decompress(data, limit)
            except (OSError, EOFError, RuntimeError, ValueError) as err:
                raise ChunkDataError(f"does not decompress ({err})") from err
            if out:
                return out

    def remaining(self) -> int:
        return self.size - self.pos

    def _check(self, n: int) -> None:
        if n < 0 or self.pos + n > self.size:
            raise ChunkDataError(f"a record of {n} bytes at {self.pos} runs past the chunk's "
                                 f"declared {self.size} bytes")

    def _more(self, need: int) -> bytes:
        """At least one and up to ``max(need, readahead)`` bytes after the buffer (``need``
        itself when it is the larger, so a large record is never overshot)."""
        if self.compression == "none":
            start = self._in_pos + self._ahead
            ask = max(need, READAHEAD)
            out = os.pread(self.fd, max(0, min(ask, self._in_end - start)), start)
            if not out:
                raise ChunkDataError("file ends inside the chunk")
        else:
            out = self._inflate(max(need, PIECE))
            if not out:
                raise ChunkDataError(f"data ends {need} bytes short of a record at {self.pos}")
        self._ahead += len(out)
        return out

    def read(self, n: int) -> bytes:
        """The next ``n`` bytes (the caller has checked ``n`` against its limit)."""
        self._check(n)
        buf, off = self._buf, self._off
        if len(buf) - off >= n:
            self._off = off + n
            self.pos += n
            return buf[off:off + n]
        parts = [buf[off:]]
        need = n - len(parts[0])
        self._buf, self._off = b"", 0
        while need:
            out = self._more(need)
            if len(out) > need:
                self._buf, self._off = out, need
                out = out[:need]
            parts.append(out)
            need -= len(out)
        self.pos += n
        return b"".join(parts)

    def skip(self, n: int) -> None:
        """Step over ``n`` bytes, decompressing at most ``PIECE`` of them at a time."""
        self._check(n)
        have = len(self._buf) - self._off
        if have >= n:
            self._off += n
            self.pos += n
            return
        need = n - have
        self._buf, self._off = b"", 0
        self.pos += n
        if self.compression == "none":
            self._ahead = self.pos
            return
        while need:
            out = self._inflate(min(need, PIECE))
            if not out:
                raise ChunkDataError(f"data ends {need} bytes short of a record")
            need -= len(out)
        self._ahead = self.pos
