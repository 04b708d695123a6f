"""A GLB reader of its own, straight from the chunks (no glTF library in between), and the
Khronos glTF validator run from the tests.

:func:`read_glb` checks the container (header, 4-byte chunk alignment, one buffer) and
returns the JSON document and one array per accessor; :func:`display_colors` turns a
linear COLOR_0 back into the display (gamma 2.2) uint8 colours that qjulia's colour
palettes make. :func:`khronos_validate` runs ``tests/meshing/gltf_validate.mjs`` (node and
the npm package gltf-validator, which ``.ci/run`` installs into ``./node_modules``).
"""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
VALIDATE_SCRIPT = ROOT / "tests" / "meshing" / "gltf_validate.mjs"

_DTYPES = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_NORM = {5123: 65535.0, 5121: 255.0}


def read_glb(data: bytes) -> tuple[dict, list[np.ndarray]]:
    """(the JSON document, one array per accessor: (count, width), or (count,) for SCALAR, in
    the accessor's component type, not de-normalised) of GLB bytes."""
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data)), (magic, version, length)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0 and 28 + jlen + blen == len(data)
    assert doc["buffers"] == [{"byteLength": blen}]
    binary = data[28 + jlen:]
    arrays = []
    for acc in doc["accessors"]:
        view = doc["bufferViews"][acc["bufferView"]]
        w = _WIDTH[acc["type"]]
        a = np.frombuffer(binary, _DTYPES[acc["componentType"]], count=acc["count"] * w,
                          offset=view["byteOffset"] + acc.get("byteOffset", 0))
        arrays.append(a.reshape(acc["count"], w) if w > 1 else a)
    return doc, arrays


def primitive(data: bytes) -> tuple[dict, dict, dict[str, np.ndarray]]:
    """(document, the first primitive, {attribute name: array, "indices": (F, 3)}) of GLB bytes."""
    doc, arrays = read_glb(data)
    prim = doc["meshes"][0]["primitives"][0]
    att = {k: arrays[i] for k, i in prim["attributes"].items()}
    att["indices"] = arrays[prim["indices"]].reshape(-1, 3)
    return doc, prim, att


def display_colors(doc: dict, prim: dict, color: np.ndarray) -> np.ndarray:
    """(V, 4) uint8 display colours of a linear COLOR_0 array (VEC3 or VEC4, float or normalised
    integers): 255 * linear ** (1 / 2.2), alpha as is (255 for VEC3)."""
    acc = doc["accessors"][prim["attributes"]["COLOR_0"]]
    lin = np.asarray(color, np.float64) / _NORM.get(acc["componentType"], 1.0)
    out = np.full((lin.shape[0], 4), 255, np.uint8)
    out[:, :3] = np.clip(np.rint(255 * lin[:, :3] ** (1 / 2.2)), 0, 255)
    if lin.shape[1] == 4:
        out[:, 3] = np.clip(np.rint(255 * lin[:, 3]), 0, 255)
    return out


class ValidatorMissing(RuntimeError):
    """node or the npm package gltf-validator is not there."""


def khronos_validate(paths) -> dict:
    """{path: the Khronos glTF validator's report} of the files (one node process for all);
    the validator's version under the key "validator". ValidatorMissing (with what to install)
    when node or gltf-validator is not installed."""
    node = shutil.which("node")
    if node is None:
        raise ValidatorMissing("node is not installed (Debian: apt-get install nodejs npm), so the Khronos glTF "
                               "validator cannot run")
    paths = [str(p) for p in paths]
    # the script's import resolves from its folder up: ./node_modules of the repository
    r = subprocess.run([node, str(VALIDATE_SCRIPT), *paths], capture_output=True, text=True, timeout=120, cwd=ROOT)
    if r.returncode != 0 and ("ERR_MODULE_NOT_FOUND" in r.stderr or "Cannot find package" in r.stderr):
        raise ValidatorMissing("the npm package gltf-validator is not installed: npm install --no-save --prefix . "
                               "'gltf-validator@^2.0.0-dev.3.10' in the repository (.ci/run does)")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    out = json.loads(r.stdout)
    return {"validator": out["validator"], **out["reports"]}
