"""The .svb format: round trip, versions, corruption, truncation, atomic writes."""

import json

import numpy as np
import pytest

import svgeom
from conftest import MESHES
from svgeom.bakefile import FORMAT_VERSION, MAGIC
from svgeom.errors import BadFile


@pytest.fixture(scope="module")
def baked():
    return svgeom.bake([MESHES / "bunny.ply", MESHES / "spot.obj"], [(0.2, 0.5, 0.3, 1), (0.1, 1, 0.3, 0)])


def test_round_trip_preserves_everything(baked, tmp_path):
    path = tmp_path / "b.svb"
    baked.save(path)
    loaded = svgeom.load_bake(path)
    assert np.array_equal(loaded.vertices, baked.vertices) and np.array_equal(loaded.faces, baked.faces)
    assert np.array_equal(loaded.object_ids, baked.object_ids) and loaded.object_names == baked.object_names
    assert loaded.inputs == baked.inputs and loaded.parameters == baked.parameters
    for a, b in zip(loaded.volumes, baked.volumes):
        assert a.light == b.light
        assert np.array_equal(a.indices, b.indices) and a.groups == b.groups
        ta, ma, ra = a.expand()
        tb, mb, rb = b.expand()
        assert np.array_equal(ta, tb) and np.array_equal(ma, mb) and np.array_equal(ra, rb)


def with_arrays(path, change):
    """Rewrite the bake file at ``path`` with its arrays passed through ``change`` (a dict of name -> array
    in, one out), offsets and CRC-32s recomputed: a file as another writer would have laid it out."""
    import zlib

    from svgeom.bakefile import _PREAMBLE, _read_arrays, _read_header

    data = path.read_bytes()
    header, start = _read_header(path, data)
    arrays = change(_read_arrays(path, data, header, start))
    blobs, table, offset = [], {}, 0
    for name, array in arrays.items():
        raw = np.ascontiguousarray(array).tobytes()
        table[name] = {"dtype": array.dtype.str, "shape": list(array.shape), "offset": offset,
                       "nbytes": len(raw), "crc32": zlib.crc32(raw)}
        blobs.append(raw + b"\0" * ((-len(raw)) % 8))
        offset += len(blobs[-1])
    header["arrays"] = table
    body = json.dumps(header).encode()
    body += b" " * ((-(len(body) + _PREAMBLE)) % 8)
    path.write_bytes(data[:12] + np.uint64(len(body)).astype("<u8").tobytes()
                     + np.uint32(zlib.crc32(body)).astype("<u4").tobytes() + body + b"".join(blobs))


def test_reach_lists_round_trip_and_the_old_bitset_still_loads(baked, tmp_path):
    """Each light's reach is stored as per-caster lists; a file written before them, with the O × O bitset
    instead, loads to the same lists; lists that do not fit the objects are refused."""
    from svgeom.bakefile import pack_bits

    assert all(volume.reach is not None for volume in baked.volumes)
    path = tmp_path / "b.svb"
    baked.save(path)
    for loaded, volume in zip(svgeom.load_bake(path).volumes, baked.volumes):
        assert loaded.reach.same_as(volume.reach)

    def as_bitsets(arrays):
        out = {k: v for k, v in arrays.items() if ".reach_" not in k}
        for i, volume in enumerate(baked.volumes):
            out[f"light{i}.reach"] = pack_bits(volume.reach.matrix().reshape(-1))
        return out

    with_arrays(path, as_bitsets)
    for loaded, volume in zip(svgeom.load_bake(path).volumes, baked.volumes):
        assert loaded.reach.same_as(volume.reach)
    baked.save(path)
    with_arrays(path, lambda arrays: {**arrays, "light0.reach_boxes": arrays["light0.reach_boxes"] + 7})
    with pytest.raises(BadFile, match="light 0 reach lists do not match the objects"):
        svgeom.load_bake(path)


def test_file_stores_no_cap_geometry(baked, tmp_path):
    """Per light only side edges and two bitsets: far smaller than explicit cap triangles would be."""
    path = tmp_path / "b.svb"
    baked.save(path)
    caps = sum(int(v.casting.sum()) for v in baked.volumes)
    scene_bytes = baked.vertices.nbytes + baked.faces.size * 4 + len(baked.faces) * 4
    assert path.stat().st_size < scene_bytes + caps * 12 / 4 + 200_000


def test_groups_order_sides_then_dark_then_light_caps(baked):
    for volume in baked.volumes:
        roles = [g.role for g in volume.groups]
        has_dark = svgeom.DARK_CAP in roles  # a directional light has dark caps only where clamped
        expected = [svgeom.SIDE] * (len(roles) - (2 if has_dark else 1))
        expected += [svgeom.DARK_CAP] if has_dark else []
        assert roles == expected + [svgeom.LIGHT_CAP]
        starts = [g.start for g in volume.groups]
        assert starts == sorted(starts) and volume.groups[-1].start + volume.groups[-1].count == len(volume.indices)


def test_wrong_version_is_rejected(baked, tmp_path):
    path = tmp_path / "b.svb"
    baked.save(path)
    data = bytearray(path.read_bytes())
    data[8:12] = np.uint32(FORMAT_VERSION + 1).tobytes()
    path.write_bytes(bytes(data))
    with pytest.raises(BadFile, match=f"version {FORMAT_VERSION + 1} is not supported"):
        svgeom.load_bake(path)


def test_not_a_bake_is_rejected(tmp_path):
    path = tmp_path / "x.svb"
    path.write_bytes(b"hello world, definitely not a bake file")
    with pytest.raises(BadFile, match="bad magic"):
        svgeom.load_bake(path)


@pytest.mark.parametrize("cut", [0.5, 0.99])
def test_truncated_file_is_rejected(baked, tmp_path, cut):
    path = tmp_path / "b.svb"
    baked.save(path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(BadFile, match="truncated"):
        svgeom.load_bake(path)


def test_truncated_inside_header_is_rejected(baked, tmp_path):
    path = tmp_path / "b.svb"
    baked.save(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(BadFile, match="truncated"):
        svgeom.load_bake(path)


@pytest.mark.parametrize("where", ["header", "data"])
def test_corrupt_file_is_rejected(baked, tmp_path, where):
    path = tmp_path / "b.svb"
    baked.save(path)
    data = bytearray(path.read_bytes())
    assert data[:8] == MAGIC
    header_end = 24 + int(np.frombuffer(bytes(data[12:20]), "<u8")[0])
    position = 40 if where == "header" else header_end + 100  # inside the vertex array
    data[position] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(BadFile, match="corrupt"):
        svgeom.load_bake(path)


def test_failed_write_leaves_existing_file_untouched(baked, tmp_path, monkeypatch):
    path = tmp_path / "b.svb"
    path.write_bytes(b"precious")

    def explode(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("svgeom.bakefile._encode", explode)
    with pytest.raises(RuntimeError):
        baked.save(path)
    assert path.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.svb"]  # no temporary file left behind


def test_no_caps_bake_has_no_cap_groups_but_verifies(tmp_path):
    from svgeom.intake import load_scene
    from svgeom.verify import all_agree, verify_bake

    scene = load_scene([MESHES / "Spider_binary.stl"])
    result = svgeom.bake(scene, [(1, 5, 2, 1)], caps=False)
    path = tmp_path / "nocaps.svb"
    result.save(path)
    loaded = svgeom.load_bake(path)
    assert not loaded.volumes[0].has_caps
    assert {g.role for g in loaded.volumes[0].groups} == {svgeom.SIDE}
    assert all_agree(verify_bake(loaded, scene, points=300))


def forged(baked, tmp_path, change_header=None, change_array=None):
    """The bake's file with its header or one array replaced, with valid CRC-32s: only validation can
    refuse it."""
    import json
    import zlib

    from svgeom.bakefile import _PREAMBLE, FORMAT_VERSION, MAGIC, _encode

    chunks = _encode(baked)
    header = json.loads(chunks[0][_PREAMBLE:])
    arrays = [bytes(chunk) for chunk in chunks[1:]]
    if change_array:
        name, array = change_array
        names = list(header["arrays"])
        index = 2 * names.index(name)
        data = np.ascontiguousarray(array).tobytes()
        offset = header["arrays"][name]["offset"]
        arrays = arrays[:index] + [data, b"\0" * ((-len(data)) % 8)] + arrays[index + 2:]
        header["arrays"][name] = {"dtype": array.dtype.str, "shape": list(array.shape), "offset": offset,
                                  "nbytes": len(data), "crc32": zlib.crc32(data)}
        shift = len(data) + (-len(data)) % 8 - (header["arrays"][names[index // 2 + 1]]["offset"] - offset
                                               if index // 2 + 1 < len(names) else 0)
        for later in names[index // 2 + 1:]:
            header["arrays"][later]["offset"] += shift
    text = change_header(header) if change_header else json.dumps(header)
    body = text.encode() if isinstance(text, str) else text
    preamble = (MAGIC + np.uint32(FORMAT_VERSION).astype("<u4").tobytes()
                + np.uint64(len(body)).astype("<u8").tobytes() + np.uint32(zlib.crc32(body)).astype("<u4").tobytes())
    path = tmp_path / "forged.svb"
    path.write_bytes(preamble + body + b"".join(arrays))
    return path


def _drop(key):
    def change(header):
        del header[key]
        return json.dumps(header)
    return change


def _no_lights(header):
    header["lights"] = []
    return json.dumps(header)


@pytest.mark.parametrize("change, message", [
    (lambda header: "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (_drop("inputs"), "'inputs'"), (_drop("parameters"), "'parameters'"), (_drop("statistics"), "'statistics'"),
    (_no_lights, "no lights"),
], ids=["deep", "no inputs", "no parameters", "no statistics", "no lights"])
def test_forged_headers_with_valid_crcs_are_refused(baked, tmp_path, change, message):
    with pytest.raises(svgeom.BadFile, match=message):
        svgeom.load_bake(forged(baked, tmp_path, change_header=change))


@pytest.mark.parametrize("name, array", [
    ("vertices", np.zeros(12)), ("faces", np.array([[0, 1, -2]], "<i4")), ("vertices", np.full((4, 3), np.nan)),
], ids=["1-D vertices", "signed faces", "NaN vertices"])
def test_forged_arrays_with_valid_crcs_are_refused(baked, tmp_path, name, array):
    with pytest.raises(svgeom.BadFile, match=f"array {name}"):
        svgeom.load_bake(forged(baked, tmp_path, change_array=(name, array)))


def test_objects_sharing_vertices_are_refused(baked, tmp_path):
    """svkit's objects never share vertices (welding stays inside an object), and a volume's caps and sides
    are counted per object on that assumption: a file whose object ids give one vertex two objects is
    corrupt, refused in one line rather than drawn with group ranges that miss its index buffer."""
    object_ids = baked.object_ids.astype("<u4").copy()
    object_ids[0] = 1 - object_ids[0]  # one bunny triangle handed to the cow: its corners now have two objects
    with pytest.raises(svgeom.BadFile, match="objects share vertices"):
        svgeom.load_bake(forged(baked, tmp_path, change_array=("object_ids", object_ids)))
