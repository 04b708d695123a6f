"""Two outputs of one command that are the same file are refused before any work
(:func:`qjulia.io.files.check_outputs`, and the mesh job's output trio
:func:`qjulia.meshing.pipeline.output_paths`): the same path spelled differently, a symlink
to the other output (also dangling, also through a symlinked directory, also a chain).

What is NOT the same file: names that differ only in case on a case-sensitive file system
('a.stl' and 'A.STL' are two files there, and both are written), and hard links (each name
gets its own new file: the writer replaces names, it never writes into the old inode). On a
case-insensitive file system the two spellings name one file, and must be refused.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import os

import pytest

from qjulia.io.files import OutputError, OutputSet, check_outputs
from qjulia.meshing.pipeline import output_paths

J = (".json",)


def case_sensitive(d):
    probe = d / "CaseProbe.tmp"
    probe.write_bytes(b"")
    try:
        return not (d / "caseprobe.tmp").exists()
    finally:
        probe.unlink()


@pytest.mark.parametrize("spelling", ["same", "dotdot", "relative", "relative dotdot"])
def test_one_path_spelled_two_ways_is_named_twice(tmp_path, monkeypatch, spelling):
    """Catches: outputs compared as given, not as the file they name."""
    (tmp_path / "sub").mkdir()
    a = tmp_path / "a.json"
    other = {"same": a, "dotdot": tmp_path / "sub" / ".." / "a.json", "relative": "a.json",
             "relative dotdot": "sub/../sub/../a.json"}[spelling]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="named twice"):
        check_outputs((a, J), (other, J))


@pytest.mark.parametrize("kind", ["file link", "dangling link", "link chain", "directory link"])
def test_a_symlink_to_the_other_output_is_named_twice(tmp_path, kind):
    """Catches: outputs compared without following symlinks (the link itself, or only its
    last component)."""
    a = tmp_path / "a.json"
    if kind != "dangling link":
        a.write_text("{}")
    if kind == "directory link":
        (tmp_path / "d").mkdir()
        a = tmp_path / "d" / "a.json"
        (tmp_path / "dl").symlink_to(tmp_path / "d")
        other = tmp_path / "dl" / "a.json"
    else:
        other = tmp_path / "link.json"
        if kind == "link chain":
            (tmp_path / "mid.json").symlink_to(a)
            other.symlink_to(tmp_path / "mid.json")
        else:
            other.symlink_to(a)
    with pytest.raises(OutputError, match="named twice"):
        check_outputs((a, J), (other, J))
    with pytest.raises(OutputError, match="named twice"):
        check_outputs((other, J), (a, J))
    with pytest.raises(OutputError, match="named twice"):      # the transaction checks the same
        tx = OutputSet()
        tx.add(a, b"1", allowed=J)
        tx.add(other, b"2", allowed=J)
        tx.commit()


def test_mesh_stats_json_that_is_the_sidecar_is_named_twice(tmp_path):
    """qjulia mesh -o m.stl --json m.stl.json, or --json a link to the sidecar: refused
    before the work, nothing written."""
    m = tmp_path / "m.stl"
    with pytest.raises(OutputError, match="named twice"):
        output_paths(m, tmp_path / "m.stl.json")
    (tmp_path / "stats.json").symlink_to(tmp_path / "m.stl.json")     # dangling: the sidecar is new
    with pytest.raises(OutputError, match="named twice"):
        output_paths(m, tmp_path / "stats.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stats.json"]
    out, side, js = output_paths(m, tmp_path / "other.json")            # the control
    assert (out, side, js) == (m, tmp_path / "m.stl.json", tmp_path / "other.json")


def test_names_differing_only_in_case(tmp_path):
    """On this file system: case-sensitive, 'a.stl' and 'A.STL' are two files, both accepted and
    both written with their own bytes; case-insensitive, they are one file and refused.
    Catches: outputs compared case-folded on a case-sensitive file system (or not compared
    at all on a case-insensitive one)."""
    a, b = tmp_path / "a.json", tmp_path / "A.JSON"
    if case_sensitive(tmp_path):
        assert check_outputs((a, J), (b, J)) == [a, b]
        tx = OutputSet()
        tx.add(a, b"lower", allowed=J)
        tx.add(b, b"upper", allowed=J)
        tx.commit()
        assert a.read_bytes() == b"lower" and b.read_bytes() == b"upper"
        assert output_paths(tmp_path / "m.stl", tmp_path / "M.STL.JSON")[2] == tmp_path / "M.STL.JSON"
    else:
        a.write_text("{}")
        with pytest.raises(OutputError, match="named twice"):
            check_outputs((a, J), (b, J))


def test_hard_links_are_two_outputs(tmp_path):
    """A hard link names the same inode, but the writer replaces names: each name gets its own
    new file, so the two are not the same output."""
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text("{}")
    os.link(a, b)
    assert check_outputs((a, J), (b, J)) == [a, b]
    tx = OutputSet()
    tx.add(a, b"1", allowed=J)
    tx.add(b, b"2", allowed=J)
    tx.commit()
    assert a.read_bytes() == b"1" and b.read_bytes() == b"2"
