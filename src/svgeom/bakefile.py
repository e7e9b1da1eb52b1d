"""The Bake object and the ``.svb`` file format (specified in docs/FORMAT.md).

Layout: an 8-byte magic, a little-endian u32 format version, a u64 header length, a u32 CRC-32 of the header,
the UTF-8 JSON header, then 8-byte-aligned raw little-endian arrays, each listed in the header with dtype,
shape, offset and CRC-32. The scene's vertices are stored once and shared by every light (the extended
w = 1 / w = 0 buffer is implicit); per light only the oriented silhouette edges (sorted by multiplicity,
the multiplicity runs in the header) and two bitsets over the scene triangles (casting, flipped) are stored:
caps are never stored as geometry. Writes go to a temporary file renamed into place.
"""

import glob
import json
import os
import tempfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import BadFile, BadInput
from .intake import MEMORY_PREFIX, RECEIVER, OfScene, SceneMesh, Source, caster_faces, sha256_of, vertex_objects
from .lights import Light
from .reach import Reach
from .volumes import Volume, multiplicity_runs

MAGIC = b"SVKBAKE\x00"
FORMAT_VERSION = 2
#: Versions this svkit reads: 1 (point and directional lights as bare 4-vectors) and 2 (lights with kinds).
READABLE_VERSIONS = (1, 2)
_PREAMBLE = 8 + 4 + 8 + 4


@dataclass(eq=False)
class Bake(OfScene):
    """A scene and its shadow volumes for one or more lights: what ``svgeom.bake`` returns and files hold.

    The scene is the ``SceneMesh`` the volumes were baked from (its welded vertices, cleaned triangles,
    objects, roles and sources); the bake's own facts are its parameters, statistics and volumes."""

    scene: SceneMesh
    parameters: dict
    statistics: dict
    volumes: list[Volume] = field(default_factory=list)
    location: Path | None = None  # the file it was read from or last saved to

    @property
    def vertex_objects(self) -> np.ndarray:
        return vertex_objects(self.faces, self.object_ids, len(self.vertices))

    @property
    def caster_faces(self) -> np.ndarray:
        return caster_faces(self.object_roles, self.object_ids)

    @property
    def receiver_faces(self) -> np.ndarray:
        return (self.object_roles[self.object_ids] & RECEIVER) != 0

    @property
    def inputs(self) -> list[dict]:
        return [{"path": s.path, "sha256": s.sha256, "role": s.role} for s in self.sources]

    @property
    def lights(self) -> list[Light]:
        return [volume.light for volume in self.volumes]

    def check_inputs(self, mesh_dir=None) -> None:
        """Find every recorded source and check its content: beside the bake (the path relative to it that
        the file records: a bake moved with its meshes), where it was, or in ``mesh_dir`` by name (a bake
        moved without them). Where it is found becomes its path; BadInput if it is missing or changed."""
        for index, source in enumerate(self.sources):
            if source.path.startswith(MEMORY_PREFIX):
                continue  # baked from an in-memory mesh: nothing on disk to compare
            candidates = []
            if source.relative is not None and self.location is not None:
                candidates.append(self.location.parent / source.relative)
            candidates.append(Path(source.path))
            if mesh_dir is not None:
                candidates.append(Path(mesh_dir) / Path(source.path).name)
            found = next((path for path in candidates if path.is_file()), None)
            if found is None:
                hint = "" if mesh_dir is not None else " (give --mesh-dir DIR if the meshes moved)"
                raise BadInput(f"{source.path}: input of this bake is missing{hint}")
            if sha256_of(found) != source.sha256:
                raise BadInput(f"{found}: changed since it was baked (SHA-256 differs); bake it again")
            self.scene.sources[index] = replace(source, path=str(found.resolve()))

    def save(self, path) -> None:
        write_bake(self, path)
        self.location = Path(path)


def without_timings(statistics: dict) -> dict:
    """``statistics`` less what describes the run rather than the bake — seconds (``timings``, ``time_*``)
    — which are kept in memory and printed but never written: a bake file is a function of its inputs,
    options and svkit version alone, so a parallel bake equals the serial one byte for byte and a build
    pipeline can compare outputs by content."""
    return {key: without_timings(value) if isinstance(value, dict) else value for key, value in statistics.items()
            if key != "timings" and not key.startswith("time_")}


def pack_bits(mask: np.ndarray) -> np.ndarray:
    """A bool array as the file's bitsets: little bit order, ⌈n/8⌉ bytes."""
    return np.packbits(mask.astype(bool), bitorder="little")


def unpack_bits(bits: np.ndarray, count: int) -> np.ndarray:
    return np.unpackbits(bits, count=count, bitorder="little").astype(bool)


def side_runs(multiplicity: np.ndarray) -> list[list[int]]:
    """Sorted multiplicities as the file's ``side_runs``: ``[value, count]`` pairs."""
    return [[int(v), int(c)] for v, c in zip(*multiplicity_runs(multiplicity))]


def runs_multiplicity(runs) -> np.ndarray:
    """The inverse of ``side_runs``: (S,) int64."""
    return np.concatenate([np.full(count, value, np.int64) for value, count in runs] or [np.zeros(0, np.int64)])


def _recorded_inputs(bake: Bake, where) -> list[dict]:
    """The header's inputs: as given (absolute), and — for a file written to ``where`` — relative to its
    directory too, so that the bake still finds its meshes when both move together."""
    entries = []
    for source in bake.sources:
        entry = {"path": source.path, "sha256": source.sha256, "role": source.role}
        if where is not None and not source.path.startswith(MEMORY_PREFIX):
            try:
                entry["relative"] = os.path.relpath(source.path, Path(where).resolve().parent)
            except ValueError:  # another drive (Windows): only the absolute path
                pass
        entries.append(entry)
    return entries


def _encode(bake: Bake, where=None) -> list:
    """The file as a list of byte chunks (the preamble and header, then each array's buffer and padding),
    so that writing it never holds a second copy of the arrays. ``where``: the path it is written to."""
    arrays: dict[str, np.ndarray] = {
        "vertices": np.asarray(bake.vertices, "<f8"),
        "faces": bake.faces.astype("<u4"),
        "object_ids": bake.object_ids.astype("<u4"),
        "object_roles": bake.object_roles.astype("u1"),
    }
    lights = []
    for i, volume in enumerate(bake.volumes):
        arrays[f"light{i}.side_edges"] = volume.side_edges.astype("<u4")
        arrays[f"light{i}.casting"] = pack_bits(volume.casting)
        arrays[f"light{i}.flipped"] = pack_bits(volume.flipped)
        if volume.clamp_planes is not None:
            arrays[f"light{i}.clamp_planes"] = volume.clamp_planes.astype("<f8")
        if volume.near_planes is not None:
            arrays[f"light{i}.near_planes"] = volume.near_planes.astype("<f8")
        if volume.reach is not None:
            arrays[f"light{i}.reach_offsets"] = volume.reach.offsets.astype("<u8")
            arrays[f"light{i}.reach_boxes"] = volume.reach.boxes.astype("<u4")
        lights.append({
            **volume.light.as_record(),
            "has_caps": volume.has_caps,
            "side_runs": side_runs(volume.side_multiplicity),
            "groups": [list(map(int, g)) for g in volume.groups],
            "statistics": without_timings(volume.stats),
        })
    blobs, table, offset = [], {}, 0
    for name, array in arrays.items():
        data = np.ascontiguousarray(array).reshape(-1).view(np.uint8)  # the buffer, not a copy
        table[name] = {"dtype": array.dtype.str, "shape": list(array.shape), "offset": offset,
                       "nbytes": len(data), "crc32": zlib.crc32(data)}
        padding = (-len(data)) % 8
        blobs += [data, b"\x00" * padding]
        offset += len(data) + padding
    header = {
        "format": "svkit-bake", "version": FORMAT_VERSION,
        "inputs": _recorded_inputs(bake, where), "objects": bake.object_names,
        "parameters": bake.parameters, "statistics": without_timings(bake.statistics),
        "lights": lights, "arrays": table,
    }
    header_bytes = json.dumps(header, separators=(",", ":")).encode()
    header_bytes += b" " * ((-(len(header_bytes) + _PREAMBLE)) % 8)
    preamble = (MAGIC + np.uint32(FORMAT_VERSION).astype("<u4").tobytes()
                + np.uint64(len(header_bytes)).astype("<u8").tobytes()
                + np.uint32(zlib.crc32(header_bytes)).astype("<u4").tobytes())
    return [preamble + header_bytes, *blobs]


def write_atomic(path, data) -> None:
    """Write to a temporary file beside ``path``, then rename: a reader never sees a partial file."""
    write_all_atomic({path: data})


def write_all_atomic(files: dict) -> None:
    """Write several outputs so that either all of them are replaced or none is: every directory is checked
    and every temporary file written before the first rename. Each value is bytes or a list of byte chunks."""
    staged = []
    try:
        for path, data in files.items():
            path = Path(path)
            directory = path.parent if str(path.parent) else Path(".")
            if not directory.is_dir():
                raise BadInput(f"{path}: directory {directory} does not exist")
            try:
                remove_stale_temporaries(path)
                handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                                                     dir=directory)
                staged.append((temporary, path))
                with os.fdopen(handle, "wb") as out:
                    for chunk in [data] if isinstance(data, (bytes, bytearray, memoryview)) else data:
                        out.write(chunk)
            except OSError as error:  # a full disk or a read-only directory: name the output, not the temp file
                raise BadInput(f"{path}: cannot write ({error.strerror or error})") from None
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temporary, 0o666 & ~umask)
        for temporary, path in staged:
            os.replace(temporary, path)
    finally:
        for temporary, _ in staged:
            if os.path.exists(temporary):
                os.unlink(temporary)


def remove_stale_temporaries(path: Path) -> None:
    """Delete temporary files of ``path`` left by writers that died (killed mid-write): their names carry
    the writer's process id, and a file is removed only when that process no longer exists."""
    directory = path.parent if str(path.parent) else Path(".")
    for candidate in directory.glob(f".{glob.escape(path.name)}.*.tmp"):
        parts = candidate.name[len(path.name) + 2:].split(".")
        if len(parts) < 3 or not parts[0].isdigit():
            continue
        try:
            os.kill(int(parts[0]), 0)
        except ProcessLookupError:
            candidate.unlink(missing_ok=True)
        except (PermissionError, OverflowError):
            continue


def write_bake(bake: Bake, path) -> None:
    write_atomic(path, _encode(bake, path))


def _read_header(path: Path, data: bytes) -> tuple[dict, int]:
    if len(data) < _PREAMBLE or data[:8] != MAGIC:
        raise BadFile(f"{path}: not an svkit bake file (bad magic)")
    version = int(np.frombuffer(data, "<u4", 1, 8)[0])
    if version not in READABLE_VERSIONS:
        raise BadFile(f"{path}: bake format version {version} is not supported "
                      f"(this svkit reads {', '.join(map(str, READABLE_VERSIONS))})")
    length = int(np.frombuffer(data, "<u8", 1, 12)[0])
    crc = int(np.frombuffer(data, "<u4", 1, 20)[0])
    if _PREAMBLE + length > len(data):
        raise BadFile(f"{path}: truncated (header runs past the end of the file)")
    header_bytes = data[_PREAMBLE:_PREAMBLE + length]
    if zlib.crc32(header_bytes) != crc:
        raise BadFile(f"{path}: corrupt header (CRC-32 mismatch)")
    try:
        header = json.loads(header_bytes)
    except ValueError:
        raise BadFile(f"{path}: corrupt header (not JSON)") from None
    except RecursionError:
        raise BadFile(f"{path}: corrupt header (JSON nested too deeply)") from None
    problem = header_problem(header)
    if problem:
        raise BadFile(f"{path}: corrupt header ({problem})")
    return header, _PREAMBLE + length


def _is_number_list(value, count) -> bool:
    return (isinstance(value, list) and len(value) == count
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value))


def header_problem(header) -> str | None:
    """What is wrong with a parsed header's structure (types and shapes, before any value is used), or
    None. The arrays' own dtypes, shapes and ranges are checked when they are read."""
    if not isinstance(header, dict):
        return "not a JSON object"
    expected = {"inputs": list, "objects": list, "parameters": dict, "statistics": dict, "lights": list,
                "arrays": dict}
    for key, kind in expected.items():
        if not isinstance(header.get(key), kind):
            return f"'{key}' missing or not a {kind.__name__}"
    for entry in header["inputs"]:
        if not (isinstance(entry, dict) and all(isinstance(entry.get(k), str) for k in ("path", "sha256", "role"))
                and isinstance(entry.get("relative", ""), str)):
            return "an input is not {path, sha256, role[, relative]}"
    if not all(isinstance(name, str) for name in header["objects"]):
        return "an object name is not a string"
    if not header["lights"]:
        return "no lights"
    for index, light in enumerate(header["lights"]):
        if not isinstance(light, dict) or not _is_number_list(light.get("light"), 4):
            return f"light {index} has no 4-vector"
        if not isinstance(light.get("has_caps"), bool) or not isinstance(light.get("statistics"), dict):
            return f"light {index}: has_caps or statistics missing"
        runs = light.get("side_runs")
        if not isinstance(runs, list) or not all(
                _is_number_list(run, 2) and all(isinstance(x, int) for x in run) and run[0] >= 1 and run[1] >= 0
                for run in runs):
            return f"light {index}: side_runs are not [multiplicity >= 1, count >= 0] pairs"
    for name, entry in header["arrays"].items():
        if not (isinstance(entry, dict) and isinstance(entry.get("dtype"), str)
                and isinstance(entry.get("shape"), list)
                and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in entry["shape"])
                and all(isinstance(entry.get(k), int) and entry[k] >= 0 for k in ("offset", "nbytes", "crc32"))):
            return f"array {name}: entry is not {{dtype, shape, offset, nbytes, crc32}}"
    return None


#: What each array must be: (dtype kinds allowed, number of dimensions, size of the last dimension or None).
ARRAY_SHAPES = {"vertices": ("f", 2, 3), "faces": ("u", 2, 3), "object_ids": ("u", 1, None),
                "object_roles": ("u", 1, None), "side_edges": ("u", 2, 2), "casting": ("u", 1, None),
                "flipped": ("u", 1, None), "clamp_planes": ("f", 2, 4), "near_planes": ("f", 2, 4),
                "reach": ("u", 1, None), "reach_offsets": ("u", 1, None), "reach_boxes": ("u", 1, None)}


def _read_reach(path, arrays: dict, i: int, objects: int) -> Reach | None:
    """Light i's reach: its per-caster lists, or the (O, O) bitset files before them wrote; None if absent."""
    offsets, boxes = arrays.get(f"light{i}.reach_offsets"), arrays.get(f"light{i}.reach_boxes")
    if offsets is not None and boxes is not None:
        offsets, boxes = offsets.astype(np.int64), boxes.astype(np.int64)
        if (len(offsets) != objects + 1 or offsets[0] != 0 or offsets[-1] != len(boxes)
                or np.any(np.diff(offsets) < 0) or (len(boxes) and boxes.max() >= objects)):
            raise BadFile(f"{path}: corrupt (light {i} reach lists do not match the objects)")
        return Reach(offsets, boxes.astype(np.int32))
    bits = arrays.get(f"light{i}.reach")
    if bits is None:
        return None
    if bits.size != (objects * objects + 7) // 8:
        raise BadFile(f"{path}: corrupt (light {i} reach does not match the objects)")
    return Reach.from_matrix(unpack_bits(bits, objects * objects).reshape(objects, objects))


def _check_array(path, name: str, array: np.ndarray) -> None:
    kinds, dimensions, last = ARRAY_SHAPES.get(name.split(".")[-1], (None, None, None))
    if kinds is None:
        return
    if array.dtype.kind not in kinds or array.ndim != dimensions or (last is not None and array.shape[-1] != last):
        raise BadFile(f"{path}: corrupt (array {name} is {array.dtype.str} {list(array.shape)})")
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise BadFile(f"{path}: corrupt (array {name} has NaN or Inf)")


def _read_arrays(path: Path, data: bytes, header: dict, start: int) -> dict[str, np.ndarray]:
    arrays = {}
    for name, entry in header["arrays"].items():
        begin = start + entry["offset"]
        end = begin + entry["nbytes"]
        if end > len(data):
            raise BadFile(f"{path}: truncated (array {name} runs past the end of the file)")
        raw = data[begin:end]
        if zlib.crc32(raw) != entry["crc32"]:
            raise BadFile(f"{path}: corrupt data in array {name} (CRC-32 mismatch)")
        try:
            array = np.frombuffer(raw, np.dtype(entry["dtype"])).reshape(entry["shape"])
        except (TypeError, ValueError):
            raise BadFile(f"{path}: corrupt (array {name}: dtype or shape does not fit its bytes)") from None
        _check_array(path, name, array)
        arrays[name] = array
    return arrays


def recorded_sources(path) -> list[str]:
    """The source paths a bake file records, from its header alone (for refusing outputs over them)."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            preamble = handle.read(_PREAMBLE)
            length = int(np.frombuffer(preamble, "<u8", 1, 12)[0]) if len(preamble) == _PREAMBLE else 0
            data = preamble + handle.read(min(length, 1 << 30))
    except OSError as exc:
        raise BadFile(f"{path}: cannot read ({exc.strerror})") from None
    header, _ = _read_header(path, data)
    inputs = header.get("inputs") if isinstance(header, dict) else None
    return [entry["path"] for entry in inputs or [] if isinstance(entry, dict) and isinstance(entry.get("path"), str)
            and not entry["path"].startswith(MEMORY_PREFIX)]


def load_bake(path) -> Bake:
    """Read and validate a ``.svb`` file; wrong versions, corrupt or truncated files raise BadFile."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BadFile(f"{path}: cannot read ({exc.strerror})") from None
    header, start = _read_header(path, data)
    try:
        arrays = _read_arrays(path, data, header, start)
        vertices = arrays["vertices"].astype(np.float64)
        faces = arrays["faces"].astype(np.int64)
        object_ids = arrays["object_ids"].astype(np.int32)
        n, f = len(vertices), len(faces)
        if faces.size and faces.max() >= n:
            raise BadFile(f"{path}: corrupt (triangle index out of range)")
        objects = len(header["objects"])
        roles = arrays["object_roles"].astype(np.uint8)
        if len(roles) != objects or (object_ids.size and object_ids.max() >= objects):
            raise BadFile(f"{path}: corrupt (object ids or roles do not match the objects)")
        scene = SceneMesh(vertices, faces, object_ids, list(header["objects"]),
                          [Source(s["path"], s["sha256"], s["role"], s.get("relative")) for s in header["inputs"]],
                          object_roles=roles)
        bake = Bake(scene, header["parameters"], header["statistics"], location=path)
        vertex_objects = bake.vertex_objects
        if f and np.any(vertex_objects[faces] != object_ids[:, None]):  # what the caps' and sides' counts assume
            raise BadFile(f"{path}: corrupt (objects share vertices)")
        for i, entry in enumerate(header["lights"]):
            edges = arrays[f"light{i}.side_edges"].astype(np.int64)
            multiplicity = runs_multiplicity(entry["side_runs"])
            if len(multiplicity) != len(edges) or (edges.size and edges.max() >= n):
                raise BadFile(f"{path}: corrupt (light {i} side edges do not match their runs)")
            packed = [arrays[f"light{i}.casting"], arrays[f"light{i}.flipped"]]
            if any(bits.size != (f + 7) // 8 for bits in packed):
                raise BadFile(f"{path}: corrupt (light {i} bitsets do not match the triangles)")
            casting, flipped = (unpack_bits(bits, f) for bits in packed)
            planes = arrays.get(f"light{i}.clamp_planes")
            near = arrays.get(f"light{i}.near_planes")
            if any(p is not None and p.shape != (objects, 4) for p in (planes, near)):
                raise BadFile(f"{path}: corrupt (light {i} clamp planes do not match the objects)")
            reach = _read_reach(path, arrays, i, objects)
            try:
                light = Light.from_record(entry)
            except (BadInput, KeyError, TypeError, ValueError) as error:
                raise BadFile(f"{path}: corrupt ({error})") from None
            bake.volumes.append(Volume(
                light, vertices, faces, edges, multiplicity, casting, flipped,
                bool(entry["has_caps"]), entry["statistics"],
                clamp_planes=None if planes is None else planes.astype(np.float64),
                near_planes=None if near is None else near.astype(np.float64),
                reach=reach, vertex_objects=vertex_objects, face_objects=object_ids))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise BadFile(f"{path}: corrupt or incomplete header ({type(exc).__name__}: {exc})") from None
    return bake
