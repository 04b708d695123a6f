"""Mesh files written piece by piece (qjulia.meshing.export.mesh_stream into an OutputSet's
temporary file): the bytes equal the whole-buffer encoding and an independent construction,
no single write holds more than one chunk of faces, and an error or Ctrl-C half-way through
the stream leaves the user's files as they were."""
import io
import struct
import xml.etree.ElementTree as ET
import zipfile
import zlib

import numpy as np
import pytest
from isal import isal_zlib

import qjulia.meshing.export as E
from qjulia.io.files import OutputSet, Stream
from qjulia.meshing.export import MESH_FORMATS, STREAMED_FORMATS, encode_mesh, mesh_stream, stl_normals

CHUNK = 257   # faces per piece in these tests: many pieces, a ragged last one


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(E, "_CHUNK", CHUNK)
    monkeypatch.setattr(E, "_STL_CHUNK", CHUNK)


def a_mesh(nv=900, nf=2000, seed=3):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(nv, 3)) * 20.0
    f = rng.integers(0, nv, size=(nf, 3)).astype(np.int32)
    c = rng.integers(0, 256, size=(nv, 4)).astype(np.uint8)
    return v, f, c


class Recorder(io.BytesIO):
    """A binary file that remembers the size of every write."""

    def __init__(self):
        super().__init__()
        self.sizes = []

    def write(self, b):
        self.sizes.append(memoryview(b).nbytes)
        return super().write(b)


def test_stl_stream_is_the_independent_encoding_in_chunks(small_chunks):
    v, f, _ = a_mesh()
    rec = Recorder()
    mesh_stream(".stl", v, f).write(rec)
    data = rec.getvalue()
    v32 = v.astype(np.float32)
    tri = v32[f]
    n = stl_normals(tri)                              # the numpy twin, not the kernel the writer uses
    want = b"qjulia binary STL, millimetres".ljust(80, b" ") + struct.pack("<I", len(f)) + b"".join(
        n[i].tobytes() + tri[i].tobytes() + b"\0\0" for i in range(len(f)))
    assert data == want
    assert len(rec.sizes) == 1 + -(-len(f) // CHUNK)
    assert max(rec.sizes) == 50 * CHUNK               # never more than one chunk of records


def test_3mf_stream_equals_one_buffer_and_reads_back(small_chunks, monkeypatch):
    monkeypatch.setattr(E, "_DEFLATE_BLOCK", 4099)   # many deflate blocks, not aligned with the pieces
    v, f, c = a_mesh()
    for col in (None, c):
        data = encode_mesh(".3mf", v, f, col)
        z = zipfile.ZipFile(io.BytesIO(data))
        assert z.testzip() is None
        model = z.read("3D/3dmodel.model")
        assert model == b"".join(E._3mf_model(v, f, col))
        # the model entry is ISA-L's raw deflate of the text fed in _DEFLATE_BLOCK blocks,
        # whatever pieces the writer made (small_chunks: many)
        info = z.getinfo("3D/3dmodel.model")
        raw = data[info.header_offset + 30 + len(info.filename) + len(info.extra):][:info.compress_size]
        c = isal_zlib.compressobj(E._3MF_ISAL_LEVEL, isal_zlib.DEFLATED, -15)
        want = b"".join(c.compress(model[i:i + E._DEFLATE_BLOCK]) for i in range(0, len(model), E._DEFLATE_BLOCK))
        assert raw == want + c.flush() and zlib.decompress(raw, -15) == model
        # the small entries as zipfile writes them at level 6: the package of one buffer
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as w:
            for name in ("[Content_Types].xml", "_rels/.rels"):
                w.writestr(E._zip_info(name), z.read(name), compresslevel=6)
        assert data.startswith(buf.getvalue()[:info.header_offset])
        root = ET.fromstring(model)
        ns = {"c": E._NS_CORE}
        xyz = np.array([[float(e.get(k)) for k in "xyz"] for e in root.iterfind(".//c:vertex", ns)])
        tri = np.array([[int(e.get(k)) for k in ("v1", "v2", "v3")] for e in root.iterfind(".//c:triangle", ns)])
        assert np.array_equal(xyz.astype(np.float32), v.astype(np.float32))   # 9 digits: float32 exactly
        assert np.array_equal(tri, f)
        if col is not None:
            cols = [e.get("color") for e in root.iter(f"{{{E._NS_MAT}}}color")]
            assert cols == ["#%02X%02X%02X%02X" % tuple(x) for x in col]


def test_3mf_deflater_bytes_depend_on_the_text_only(monkeypatch):
    """_Deflater fed pieces of any sizes (empty, under, across and over a block) writes the
    bytes of the text fed in whole blocks; without python-isal the 3MF is zipfile's level 6."""
    monkeypatch.setattr(E, "_DEFLATE_BLOCK", 1000)
    rng = np.random.default_rng(5)
    text = rng.integers(48, 58, 25_000, dtype=np.uint8).tobytes()
    want = isal_zlib.compressobj(E._3MF_ISAL_LEVEL, isal_zlib.DEFLATED, -15)
    want = b"".join(want.compress(text[i:i + 1000]) for i in range(0, len(text), 1000)) + want.flush()
    for sizes in ([1] * 2500 + [22_500], [0, 999, 1, 1000, 3001, 0, 20_000 - 1], [25_000]):
        d, pos, got = E._deflater(), 0, []
        for n in sizes:
            got.append(d.compress(text[pos:pos + n]))
            pos += n
        assert pos == len(text) and b"".join(got) + d.flush() == want
    v, f, _ = a_mesh()
    monkeypatch.setattr(E, "_deflater", lambda: None)
    data = encode_mesh(".3mf", v, f)
    z = zipfile.ZipFile(io.BytesIO(data))
    model = z.read("3D/3dmodel.model")
    info = z.getinfo("3D/3dmodel.model")
    raw = data[info.header_offset + 30 + len(info.filename) + len(info.extra):][:info.compress_size]
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    assert model == b"".join(E._3mf_model(v, f)) and raw == c.compress(model) + c.flush()


@pytest.mark.parametrize("ext", list(MESH_FORMATS))
def test_every_format_streams_the_bytes_of_one_buffer(small_chunks, monkeypatch, ext, tmp_path):
    v, f, c = a_mesh(nv=300, nf=600)
    col = c if ext in E.COLOR_FORMATS else None
    want = encode_mesh(ext, v, f, col)
    monkeypatch.setattr(E, "_CHUNK", 10 ** 9)          # one piece: the whole-buffer file
    assert encode_mesh(ext, v, f, col) == want
    monkeypatch.setattr(E, "_CHUNK", CHUNK)
    out = tmp_path / f"m{ext}"
    E.write_mesh(out, v, f, col)
    assert out.read_bytes() == want
    rec = Recorder()
    mesh_stream(ext, v, f, col).write(rec)
    assert (len(rec.sizes) > 2) == (ext in STREAMED_FORMATS)


@pytest.mark.parametrize("stop", [RuntimeError, KeyboardInterrupt])
def test_a_stream_that_stops_half_way_keeps_the_old_files(tmp_path, stop):
    a, b = tmp_path / "m.stl", tmp_path / "m.stl.json"
    a.write_bytes(b"old mesh")
    b.write_bytes(b"old sidecar")

    def write(out):
        out.write(b"x" * 1000)
        raise stop("half-way")
    tx = OutputSet()
    tx.add(a, Stream(write))
    tx.add(b, b"new sidecar")
    with pytest.raises(stop):
        tx.commit()
    assert a.read_bytes() == b"old mesh" and b.read_bytes() == b"old sidecar"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.stl", "m.stl.json"]


def test_a_streamed_part_is_recorded_from_its_file(tmp_path):
    from qjulia.io.files import file_record
    a, b = tmp_path / "m.stl", tmp_path / "m.stl.json"
    tx = OutputSet()
    tx.add(a, Stream(lambda out: [out.write(bytes([i]) * 7) for i in range(5)]))
    tx.add(b, lambda: repr(tx.record(a)).encode())
    tx.commit()
    assert b.read_bytes() == repr(file_record(a.read_bytes())).encode()


def test_chunks_written_in_order_while_the_next_fills():
    """write_chunks: every chunk reaches the file in order and whole, though each write runs
    on its own thread while the next chunk fills one of two buffers (a slow file makes the
    fill outrun the write: a buffer refilled before its write finished would show); an error
    in a write is raised in the caller and nothing is written after it."""
    import threading
    import time
    bufs = [bytearray(100), bytearray(100)]
    seen = []

    class Slow(io.BytesIO):
        def write(self, b):
            seen.append(threading.current_thread().name)
            time.sleep(0.01)
            return super().write(bytes(b))

    def fill(a, b, i):
        bufs[i][:b - a] = bytes((x % 251 for x in range(a, b)))
        return memoryview(bufs[i])[:b - a]
    out = Slow()
    E.write_chunks(out, 1234, 100, fill)
    assert out.getvalue() == bytes(x % 251 for x in range(1234))
    assert len(seen) == 13 and set(seen) == {"qjulia-write"}

    class Full(io.BytesIO):
        def write(self, b):
            if self.tell() >= 300:
                raise OSError(28, "No space left on device")
            return super().write(bytes(b))
    out = Full()
    with pytest.raises(OSError, match="No space"):
        E.write_chunks(out, 1234, 100, fill)
    assert out.getvalue() == bytes(x % 251 for x in range(300))


@pytest.mark.parametrize("ext", [".stl", ".3mf"])
def test_a_streamed_mesh_is_recorded_as_written(tmp_path, small_chunks, ext, monkeypatch):
    """The record of a streamed mesh (size, SHA-256 in the sidecar) is that of the file on disk:
    hashed as written for the STL (no read-back), read back for the 3MF, whose zip writer
    seeks to patch its headers."""
    import qjulia.io.files as F
    read_back = []
    monkeypatch.setattr(F, "_file_record_of", lambda p, real=F._file_record_of: read_back.append(p) or real(p))
    v, f, _ = a_mesh()
    out = tmp_path / f"m{ext}"
    tx = OutputSet()
    tx.add(out, mesh_stream(ext, v, f))
    tx.add(tmp_path / "r.json", lambda: repr(tx.record(out)).encode())
    tx.commit()
    assert (tmp_path / "r.json").read_text() == repr(F.file_record(out.read_bytes()))
    assert len(read_back) == (ext == ".3mf")


@pytest.mark.parametrize("how", ["writelines", "seek", "truncate"])
def test_a_stream_record_is_the_file_whatever_the_writer_calls(tmp_path, how):
    """A Stream that writes through writelines (hashed as it goes), or seeks back or truncates
    to patch what it wrote (the record is then read back from the file): the sidecar's record is
    the file's bytes on disk in every case."""
    from qjulia.io.files import file_record

    def write(f):
        if how == "writelines":
            f.writelines([b"abc", b"defg"])
        else:
            f.write(b"abcdefgh")
            if how == "seek":
                f.seek(2)
                f.write(b"XY")
            else:
                f.truncate(5)
    out = tmp_path / "x.bin"
    tx = OutputSet()
    tx.add(out, Stream(write))
    tx.commit()
    assert tx.record(out) == file_record(out.read_bytes())
