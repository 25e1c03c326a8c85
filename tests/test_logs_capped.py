"""Chunk data streamed out of a real file: zstd (frames one after another) read and skipped
across decompression pieces gives the original bytes; damaged or cut data is ChunkDataError."""

from __future__ import annotations

import numpy as np
import pytest
import zstandard

from headadapt_cli.logs.capped import PIECE, ChunkDataError, ChunkStream


@pytest.fixture(scope="module")
def zstd_file(tmp_path_factory):
    """(path, offset of the data, stored size, the uncompressed bytes): two zstd frames after
    a few bytes of something else, ~2.5 pieces of data."""
    rng = np.random.default_rng(0)
    raw = rng.integers(0, 8, int(2.5 * PIECE), dtype=np.uint8).tobytes()
    cut = len(raw) // 3
    c = zstandard.ZstdCompressor()
    stored = c.compress(raw[:cut]) + c.compress(raw[cut:])
    path = tmp_path_factory.mktemp("capped") / "chunk.bin"
    path.write_bytes(b"head" + stored + b"tail")
    return path, 4, len(stored), raw


def _stream(path, datapos, datasize, size):
    f = path.open("rb")
    return f, ChunkStream(f.fileno(), datapos, datasize, "zstd", size)


def test_zstd_reads_and_skips_give_the_original_bytes(zstd_file):
    path, datapos, datasize, raw = zstd_file
    f, stream = _stream(path, datapos, datasize, len(raw))
    with f:
        got, pos = [], 0
        for step, n in enumerate((10, PIECE + 7, 3, PIECE // 2, 1000)):
            if step % 2:
                stream.skip(n)
            else:
                got.append((pos, stream.read(n)))
            pos += n
        got.append((pos, stream.read(len(raw) - pos)))
        assert stream.remaining() == 0
    for at, data in got:
        assert data == raw[at:at + len(data)]


def test_damaged_zstd_is_a_chunk_data_error(zstd_file, tmp_path):
    path, datapos, datasize, raw = zstd_file
    bad = bytearray(path.read_bytes())
    bad[datapos:datapos + 8] = b"\xff" * 8  # the first frame's magic and header
    damaged = tmp_path / "damaged.bin"
    damaged.write_bytes(bytes(bad))
    f, stream = _stream(damaged, datapos, datasize, len(raw))
    with f, pytest.raises(ChunkDataError, match="does not decompress"):
        stream.read(100)


def test_zstd_cut_short_is_a_chunk_data_error(zstd_file):
    path, datapos, datasize, raw = zstd_file
    f, stream = _stream(path, datapos, datasize // 2, len(raw))
    with f, pytest.raises(ChunkDataError):
        stream.skip(len(raw) - 1)
