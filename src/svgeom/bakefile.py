"""The Bake object and the ``.svb`` file format (specified in docs/FORMAT.md).

Layout: an 8-byte magic, a little-endian u32 format version, a u64 header length, a u32 CRC-32 of the header,
the UTF-8 JSON header, then 8-byte-aligned raw little-endian arrays, each listed in the header with dtype,
shape, offset and CRC-32. The scene's vertices are stored once and shared by every light (the extended
w = 1 / w = 0 buffer is implicit); per light only the oriented silhouette edges (sorted by multiplicity,
the multiplicity runs in the header) and two bitsets over the scene triangles (casting, flipped) are stored:
caps are never stored as geometry. Writes go to a temporary file renamed into place.
"""

import json
import os
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BadFile, BadInput
from .lights import parse_light
from .intake import BOTH, MEMORY_PREFIX, RECEIVER, Source, caster_faces, sha256_of, vertex_objects
from .volumes import Volume

MAGIC = b"SVKBAKE\x00"
FORMAT_VERSION = 1
_PREAMBLE = 8 + 4 + 8 + 4


@dataclass(eq=False)
class Bake:
    """A scene and its shadow volumes for one or more lights: what ``svgeom.bake`` returns and files hold."""

    vertices: np.ndarray  # (N, 3) float64 welded world positions
    faces: np.ndarray  # (F, 3) int64 cleaned scene triangles
    object_ids: np.ndarray  # (F,) int32
    object_names: list[str]
    sources: list[Source]
    parameters: dict
    statistics: dict
    volumes: list[Volume] = field(default_factory=list)
    object_roles: np.ndarray | None = None  # (O,) uint8 CASTER | RECEIVER flags; None: every object both

    def __post_init__(self):
        if self.object_roles is None:
            self.object_roles = np.full(len(self.object_names), BOTH, np.uint8)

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
    def lights(self) -> np.ndarray:
        return np.array([v.light for v in self.volumes]).reshape(-1, 4)

    def check_inputs(self) -> None:
        """Raise BadInput if a recorded source is missing or its content changed since baking."""
        for source in self.sources:
            if source.path.startswith(MEMORY_PREFIX):
                continue  # baked from an in-memory mesh: nothing on disk to compare
            path = Path(source.path)
            if not path.is_file():
                raise BadInput(f"{path}: input of this bake is missing")
            if sha256_of(path) != source.sha256:
                raise BadInput(f"{path}: changed since it was baked (SHA-256 differs); bake it again")

    def save(self, path) -> None:
        write_bake(self, path)


def _packed(mask: np.ndarray) -> np.ndarray:
    return np.packbits(mask.astype(bool), bitorder="little")


def _encode(bake: Bake) -> list:
    """The file as a list of byte chunks (the preamble and header, then each array's buffer and padding),
    so that writing it never holds a second copy of the arrays."""
    arrays: dict[str, np.ndarray] = {
        "vertices": np.asarray(bake.vertices, "<f8"),
        "faces": bake.faces.astype("<u4"),
        "object_ids": bake.object_ids.astype("<u4"),
        "object_roles": bake.object_roles.astype("u1"),
    }
    lights = []
    for i, volume in enumerate(bake.volumes):
        arrays[f"light{i}.side_edges"] = volume.side_edges.astype("<u4")
        arrays[f"light{i}.casting"] = _packed(volume.casting)
        arrays[f"light{i}.flipped"] = _packed(volume.flipped)
        if volume.clamp_planes is not None:
            arrays[f"light{i}.clamp_planes"] = volume.clamp_planes.astype("<f8")
        if volume.near_planes is not None:
            arrays[f"light{i}.near_planes"] = volume.near_planes.astype("<f8")
        if volume.reach is not None:
            arrays[f"light{i}.reach"] = _packed(volume.reach.reshape(-1))
        values, counts = np.unique(volume.side_multiplicity, return_counts=True)
        lights.append({
            "light": volume.light.tolist(),
            "has_caps": volume.has_caps,
            "side_runs": [[int(v), int(c)] for v, c in zip(values, counts)],
            "groups": [list(map(int, g)) for g in volume.groups],
            "statistics": volume.stats,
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
        "inputs": bake.inputs, "objects": bake.object_names,
        "parameters": bake.parameters, "statistics": bake.statistics,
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
            handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
            staged.append((temporary, path))
            with os.fdopen(handle, "wb") as out:
                for chunk in [data] if isinstance(data, (bytes, bytearray, memoryview)) else data:  # bytes or chunks
                    out.write(chunk)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temporary, 0o666 & ~umask)
        for temporary, path in staged:
            os.replace(temporary, path)
    finally:
        for temporary, _ in staged:
            if os.path.exists(temporary):
                os.unlink(temporary)


def write_bake(bake: Bake, path) -> None:
    write_atomic(path, _encode(bake))


def _read_header(path: Path, data: bytes) -> tuple[dict, int]:
    if len(data) < _PREAMBLE or data[:8] != MAGIC:
        raise BadFile(f"{path}: not an svkit bake file (bad magic)")
    version = int(np.frombuffer(data, "<u4", 1, 8)[0])
    if version != FORMAT_VERSION:
        raise BadFile(f"{path}: bake format version {version} is not supported (this svkit reads {FORMAT_VERSION})")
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
    return header, _PREAMBLE + length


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
        arrays[name] = np.frombuffer(raw, np.dtype(entry["dtype"])).reshape(entry["shape"])
    return arrays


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
        bake = Bake(vertices, faces, object_ids, list(header["objects"]),
                    [Source(s["path"], s["sha256"], s["role"]) for s in header["inputs"]],
                    header["parameters"], header["statistics"], object_roles=roles)
        vertex_objects = bake.vertex_objects
        for i, entry in enumerate(header["lights"]):
            edges = arrays[f"light{i}.side_edges"].astype(np.int64)
            multiplicity = np.concatenate(
                [np.full(count, value, np.int64) for value, count in entry["side_runs"]] or [np.zeros(0, np.int64)])
            if len(multiplicity) != len(edges) or (edges.size and edges.max() >= n):
                raise BadFile(f"{path}: corrupt (light {i} side edges do not match their runs)")
            packed = [arrays[f"light{i}.casting"], arrays[f"light{i}.flipped"]]
            if any(bits.size != (f + 7) // 8 for bits in packed):
                raise BadFile(f"{path}: corrupt (light {i} bitsets do not match the triangles)")
            casting, flipped = (np.unpackbits(bits, count=f, bitorder="little").astype(bool) for bits in packed)
            planes = arrays.get(f"light{i}.clamp_planes")
            near = arrays.get(f"light{i}.near_planes")
            reach = arrays.get(f"light{i}.reach")
            if any(p is not None and p.shape != (objects, 4) for p in (planes, near)):
                raise BadFile(f"{path}: corrupt (light {i} clamp planes do not match the objects)")
            if reach is not None:
                reach = np.unpackbits(reach, count=objects * objects, bitorder="little").astype(bool)
                reach = reach.reshape(objects, objects)
            try:
                light = parse_light(entry["light"])
            except BadInput as error:
                raise BadFile(f"{path}: corrupt ({error})") from None
            bake.volumes.append(Volume(
                light, vertices, faces, edges, multiplicity, casting, flipped,
                bool(entry["has_caps"]), entry["statistics"],
                clamp_planes=None if planes is None else planes.astype(np.float64),
                near_planes=None if near is None else near.astype(np.float64),
                reach=reach, vertex_objects=vertex_objects))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise BadFile(f"{path}: corrupt or incomplete header ({type(exc).__name__}: {exc})") from None
    return bake
