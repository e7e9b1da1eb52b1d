"""Mesh intake: load files, flatten scenes to world space, weld, drop degenerate triangles, count.

Each scene node (or each file that is a single mesh) becomes one *object*, with an id kept per triangle: the
unit later culled as a caster. Welding is done within each object, never across objects, so that every
object's shadow volume is closed on its own and can be dropped or clamped without touching the others.
"""

import hashlib
import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import compiled
from .edges import triangle_classes
from .errors import BadInput
from .lights import MAX_COORDINATE
from .readers import READERS

#: Smallest scene (bounding-box diagonal) svkit bakes: fourth powers of its size must stay normal floats.
MIN_SCENE_SIZE = 1e-50
#: A scene whose size is below this fraction of its largest coordinate is too far from the origin for its
#: own detail: fewer than four significant digits would be left to tell its vertices apart.
MIN_RELATIVE_SIZE = 1e-12

CASTER, RECEIVER = 1, 2
BOTH = CASTER | RECEIVER
ROLE_FLAGS = {"both": BOTH, "caster": CASTER, "receiver": RECEIVER}

#: Default weld tolerance, relative to the scene's bounding-box diagonal. Small enough to keep distinct
#: CAD features apart, large enough to close the float32 round-off seams of STL soups and glTF/OBJ splits.
DEFAULT_WELD_TOL = 1e-6


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and the largest coordinate on each axis of (N, D) ``points`` (N > 0), column by column:
    numpy 2.4's ``min(axis=0)`` of an (N, 3) array walks it three values at a time, 28 ms for 655k points
    against 5.5 ms for the three columns (the same values: a minimum is exact)."""
    columns = range(points.shape[1])
    return np.array([points[:, k].min() for k in columns]), np.array([points[:, k].max() for k in columns])


def diagonal(vertices: np.ndarray) -> float:
    """Length of the bounding-box diagonal: the scale every relative tolerance in svkit is measured by."""
    if not len(vertices):
        return 0.0
    low, high = bounds(vertices)
    return float(np.linalg.norm(high - low))


def vertex_objects(faces: np.ndarray, object_ids: np.ndarray, vertex_count: int) -> np.ndarray:
    """(N,) object of each vertex: objects never share vertices (welding stays inside an object)."""
    objects = np.zeros(vertex_count, np.int32)
    objects[faces.reshape(-1)] = np.repeat(object_ids, 3)
    return objects


def group_boxes(vertices: np.ndarray, corners: np.ndarray, groups: np.ndarray, count: int) -> np.ndarray:
    """(count, 2, 3) unpadded bounds of each group's vertices: ``corners`` (R, k) vertex indices per row,
    ``groups`` (R,) the group of each row. The compiled kernel for large inputs (``compiled.wanted``)."""
    if compiled.wanted(corners.size):
        return compiled.kernels().group_boxes(vertices, corners, groups, count)
    return group_boxes_reference(vertices, corners, groups, count)


def group_boxes_reference(vertices, corners, groups, count) -> np.ndarray:
    """The definition of ``kernels.group_boxes``."""
    points, point_groups = vertices[corners.reshape(-1)], np.repeat(groups, corners.shape[1])
    low, high = np.full((count, 3), np.inf), np.full((count, 3), -np.inf)
    np.minimum.at(low, point_groups, points)
    np.maximum.at(high, point_groups, points)
    return np.stack([low, high], axis=1)


def caster_faces(object_roles: np.ndarray, object_ids: np.ndarray) -> np.ndarray:
    """(F,) bool: the triangle belongs to a caster (only casters' triangles make shadows)."""
    return (object_roles[object_ids] & CASTER) != 0


@dataclass(frozen=True)
class Source:
    """An input file and its SHA-256, recorded in the bake so renders can refuse a changed source."""

    path: str
    sha256: str
    role: str = "both"  # "both", "caster" or "receiver"
    relative: str | None = None  # read from a bake file: the path relative to the bake's directory


@dataclass
class IntakeReport:
    """Every count the intake changes, so a user can see exactly what was done to their mesh."""

    triangles_in: int = 0
    vertices_in: int = 0
    welded_vertices: int = 0
    collapsed_triangles: int = 0
    zero_area_triangles: int = 0
    duplicate_triangles: int = 0
    polygons_triangulated: int = 0  # OBJ faces of more than three corners, split into a fan by the reader
    non_convex_polygons: int = 0  # ... of which not convex (a fan of those covers the wrong area)
    objects: int = 0
    weld_tol: float = 0.0  # the weld tolerance used, relative to the scene diagonal (0: not welded here)
    weld_tolerance: float = 0.0  # the same in scene units


@dataclass
class SceneMesh:
    """The cleaned scene the volumes are baked from: welded vertices, triangles, an object id per triangle."""

    vertices: np.ndarray  # (N, 3) float64
    faces: np.ndarray  # (F, 3) int64
    object_ids: np.ndarray  # (F,) int32
    object_names: list[str]
    sources: list[Source]
    report: IntakeReport = field(default_factory=IntakeReport)
    object_roles: np.ndarray | None = None  # (O,) uint8 flags CASTER | RECEIVER; None: every object both

    def __post_init__(self):
        if self.object_roles is None:
            self.object_roles = np.full(len(self.object_names), BOTH, np.uint8)


class OfScene:
    """The scene's fields, read through an object that holds a ``SceneMesh`` as ``scene`` (a bake, a
    prepared scene): one owner for them, no copies."""

    scene: SceneMesh

    @property
    def vertices(self) -> np.ndarray:
        return self.scene.vertices

    @property
    def faces(self) -> np.ndarray:
        return self.scene.faces

    @property
    def object_ids(self) -> np.ndarray:
        return self.scene.object_ids

    @property
    def object_names(self) -> list[str]:
        return self.scene.object_names

    @property
    def sources(self) -> list[Source]:
        return self.scene.sources

    @property
    def object_roles(self) -> np.ndarray:
        return self.scene.object_roles


@dataclass
class RawObject:
    """One object as loaded: world-space vertices and triangles, before welding."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_coordinates(name, vertices: np.ndarray, part: str) -> None:
    if not np.isfinite(vertices).all():  # flat first: the row by row test costs 8x as much, and only an error needs it
        bad = int((~np.isfinite(vertices).all(axis=1)).sum())
        raise BadInput(f"{name}: {bad} vertices have NaN or Inf coordinates ({part})")
    if vertices.size and np.abs(vertices).max() > MAX_COORDINATE:
        raise BadInput(f"{name}: coordinates larger than {MAX_COORDINATE:g} ({part})")


#: Default limit on the triangles a scene may expand to (instanced glTF nodes are counted once each).
MAX_TRIANGLES = 50_000_000


def check_binary_stl(path: Path) -> None:
    """A binary STL whose declared triangle count does not match its size: say so, not "no triangles"."""
    with open(path, "rb") as handle:
        head = handle.read(84)
    if len(head) < 84 or head[:5].lower() == b"solid":
        return  # ASCII (or too short to be binary): trimesh decides
    declared = int(np.frombuffer(head, "<u4", 1, 80)[0])
    size = path.stat().st_size
    if size != 84 + 50 * declared:
        raise BadInput(f"{path}: binary STL declares {declared} triangles but its {size - 84} bytes of data hold "
                       f"{(size - 84) / 50:g}")


def check_gltf_buffers(path: Path) -> None:
    """Every buffer or image a .gltf names must be a regular file (a FIFO or a device would hang the read)."""
    try:
        document = json.loads(path.read_text(encoding="utf-8", errors="replace"))
    except (ValueError, RecursionError):
        return  # not JSON: trimesh reports it
    for kind in ("buffers", "images"):
        for entry in document.get(kind, []) if isinstance(document, dict) else []:
            uri = entry.get("uri") if isinstance(entry, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                target = path.parent / uri
                if target.exists() and not target.is_file():
                    raise BadInput(f"{path}: {kind[:-1]} {uri} is not a regular file")


_POLYGON = re.compile(rb"^[ \t]*f((?:[ \t]+[^ \t\r\n]+){4,})", re.MULTILINE)
_VERTEX = re.compile(rb"^[ \t]*v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.MULTILINE)


def count_polygons(path: Path) -> tuple[int, int]:
    """(OBJ faces with more than three corners, how many of them are not convex): the reader splits each
    into a fan of triangles from its first corner, which is right for convex polygons only — the bake table
    reports both counts so that a user can check the non-convex ones."""
    if path.suffix.lower() != ".obj":
        return 0, 0
    data = path.read_bytes()
    polygons = _POLYGON.findall(data)
    if not polygons:
        return 0, 0
    try:
        positions = np.array([[float(x) for x in match] for match in _VERTEX.findall(data)])
    except ValueError:
        return len(polygons), 0  # unreadable coordinates: trimesh reports the file
    non_convex = 0
    for corners in polygons:
        try:
            indices = [int(token.split(b"/")[0]) for token in corners.split()]
        except ValueError:
            continue
        indices = [i - 1 if i > 0 else len(positions) + i for i in indices]
        if min(indices) < 0 or max(indices) >= len(positions):
            continue
        non_convex += not polygon_is_convex(positions[indices])
    return len(polygons), non_convex


def polygon_is_convex(points: np.ndarray) -> bool:
    """Whether a (planar) polygon turns the same way at every corner, about its Newell normal."""
    following = np.roll(points, -1, axis=0)
    normal = np.cross(points, following).sum(axis=0)
    turns = np.cross(following - points, np.roll(points, -2, axis=0) - following) @ normal
    return bool(np.all(turns > 0) or np.all(turns < 0))


def load_objects(path, max_triangles: int = MAX_TRIANGLES) -> list[RawObject]:
    """Read any format trimesh reads; a scene is flattened with its node transforms, one object per node.
    A scene that would expand past ``max_triangles`` (instancing) is refused before it is expanded."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: no such file")
    if path.suffix.lower() == ".stl":
        check_binary_stl(path)
    if path.suffix.lower() == ".gltf":
        check_gltf_buffers(path)
    reader = READERS.get(path.suffix.lower())
    read = reader(path) if reader else None
    objects = [RawObject(*parts) for parts in read] if read is not None else trimesh_objects(path, max_triangles)
    if not objects:
        raise BadInput(f"{path}: contains no triangles")
    for obj in objects:
        check_coordinates(path, obj.vertices, obj.name)
        if obj.faces.size and (obj.faces.min() < 0 or obj.faces.max() >= len(obj.vertices)):
            raise BadInput(f"{path}: triangle indices out of range ({obj.name})")
    return objects


def trimesh_objects(path: Path, max_triangles: int) -> list[RawObject]:
    """The objects of any file trimesh reads (what ``readers`` leaves to it)."""
    import trimesh  # noqa: PLC0415  (trimesh costs ~0.3 s to import; reading a bake file needs none of it)

    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # trimesh's warnings are noise here: problems are reported below
            loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds; all mean "cannot read"
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BadInput(f"{path}: cannot read mesh ({message})") from None
    if isinstance(loaded, trimesh.Scene):
        return scene_objects(loaded, path, path.name, max_triangles)
    if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
        return [RawObject(path.name, np.asarray(loaded.vertices, np.float64), np.asarray(loaded.faces))]
    return []


#: Past this many grid cells across the scene the cells' keys (21 bits per axis) would overflow, and the
#: reference weld (a k-d tree) is used instead. Cells are at least extent / sqrt(points) wide, so this
#: takes over a trillion points.
GRID_WELD_MAX_CELLS = 2.0 ** 20


def used_vertices(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Sorted indices of the vertices some face uses (a mask, not a sort)."""
    mask = np.zeros(vertex_count, bool)
    mask[faces.reshape(-1)] = True
    return np.flatnonzero(mask)


def weld(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tolerance`` (transitively) and drop unreferenced ones, in linear time:
    the grid-hash kernel (``kernels.grid_weld_labels``), clusters numbered in order of first use, each at
    its lowest-index member's position — the same result as ``weld_reference``."""
    if not compiled.wanted(len(faces)):
        return weld_reference(vertices, faces, tolerance)
    used = used_vertices(faces, len(vertices))
    positions = np.ascontiguousarray(vertices[used])
    low, high = bounds(positions) if len(positions) else (np.zeros(3), np.zeros(3))
    extent = float((high - low).max())
    # Cells of about one vertex spacing on a surface (extent / sqrt(count)), never below the tolerance.
    cell_size = max(tolerance, extent / np.sqrt(max(len(positions), 1)))
    if tolerance > 0 and extent / cell_size > GRID_WELD_MAX_CELLS:
        return weld_reference(vertices, faces, tolerance)
    new_of_used, first = _weld_labels(positions, tolerance, cell_size)
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = new_of_used
    return positions[first], remap[faces]


def _weld_labels(positions: np.ndarray, tolerance: float, cell_size: float):
    """The weld's kernels on ``positions`` (a C-contiguous copy, changed in place): each one's new
    vertex, and the first position of each new vertex."""
    kernels = compiled.kernels()
    positions += 0.0  # -0.0 becomes 0.0, so equal positions have equal bits
    labels = kernels.grid_weld_labels(positions, positions.view(np.int64), float(tolerance), float(cell_size))
    return kernels.first_use_numbering(labels, len(labels))


def _load_weld_kernels() -> None:
    """Load numba and the weld's kernels (the first a large scene calls) by welding one triangle:
    ``compiled.prefetch``'s work while ``load_scene`` reads the files."""
    _weld_labels(np.eye(3), 0.0, 1.0)


def weld_reference(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The definition the fast weld must agree with: exact duplicates merged by sorting, then every pair
    within ``tolerance`` from a k-d tree, clusters as connected components, numbered in order of first use,
    each keeping its lowest-index position."""
    used = np.unique(faces)
    positions = vertices[used]
    exact, exact_inverse = np.unique(positions, axis=0, return_inverse=True)
    exact_inverse = exact_inverse.reshape(-1)
    labels = np.arange(len(exact))
    if tolerance > 0 and len(exact) > 1:
        import scipy.sparse.csgraph  # noqa: PLC0415  (scipy costs ~0.2 s to import; only the reference needs it)
        from scipy.spatial import cKDTree  # noqa: PLC0415  (as above)

        pairs = cKDTree(exact).query_pairs(r=tolerance, output_type="ndarray")
        if len(pairs):
            graph = scipy.sparse.coo_matrix(
                (np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(exact), len(exact))
            )
            _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    cluster_of_used = labels[exact_inverse]
    _, first, compact = np.unique(cluster_of_used, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_of_used = rank[compact.reshape(-1)]
    welded = np.empty((len(order), 3), np.float64)
    welded[new_of_used[::-1]] = positions[::-1]  # lowest-index member wins
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = new_of_used
    return welded, remap[faces]


def clean_triangles(vertices: np.ndarray, faces: np.ndarray, area_epsilon: float):
    """Split triangles into kept, collapsed (a repeated index) and zero-area (collinear) ones."""
    collapsed = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    if compiled.wanted(len(faces)):
        doubled_area = compiled.kernels().doubled_areas(vertices, faces)
    else:
        a, b, c = (vertices[faces[:, k]] for k in range(3))
        doubled_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    zero_area = ~collapsed & (doubled_area <= area_epsilon)
    return ~(collapsed | zero_area), int(collapsed.sum()), int(zero_area.sum())


def count_duplicate_triangles(faces: np.ndarray) -> int:
    """Triangles on the same three vertices as an earlier one (either winding); kept, since they are real.
    By hashing (``kernels.duplicate_triangle_count``) for large meshes."""
    if not compiled.wanted(len(faces)):
        return count_duplicate_triangles_reference(faces)
    faces = np.ascontiguousarray(faces, np.int64)
    return int(compiled.kernels().duplicate_triangle_count(faces)) if len(faces) else 0


def count_duplicate_triangles_reference(faces: np.ndarray) -> int:
    """The definition: distinct sorted rows by ``np.unique``."""
    if not len(faces):
        return 0
    return int(len(faces) - len(np.unique(triangle_classes(faces))))


MEMORY_PREFIX = "<memory"


def scene_objects(scene, where, label: str, max_triangles: int) -> list[RawObject]:
    """A ``trimesh.Scene`` flattened with its node transforms, one object per node (named ``label:node``).
    A scene that would expand past ``max_triangles`` (instancing) is refused before it is expanded."""
    import trimesh  # noqa: PLC0415  (trimesh costs ~0.3 s to import; reading a bake file needs none of it)

    expanded = sum(len(getattr(scene.geometry[scene.graph[node][1]], "faces", []))
                   for node in scene.graph.nodes_geometry)
    if expanded > max_triangles:
        raise BadInput(f"{where}: its nodes expand to {expanded} triangles, more than the limit of "
                       f"{max_triangles} (--max-triangles)")
    objects = []
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry[geometry_name]
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            vertices = trimesh.transform_points(np.asarray(geometry.vertices, np.float64), transform)
            objects.append(RawObject(f"{label}:{node}", vertices, np.asarray(geometry.faces)))
    return objects


def objects_in_memory(index: int, mesh, max_triangles: int = MAX_TRIANGLES) -> tuple[Source, list[RawObject]]:
    """An in-memory mesh (a trimesh, or anything with ``vertices`` and ``faces``) as one object, or a
    ``trimesh.Scene`` as one object per node, and its source (a digest of the geometry)."""
    name = f"{MEMORY_PREFIX} {index}>"
    if hasattr(mesh, "graph") and hasattr(mesh, "geometry"):  # a trimesh.Scene
        objects = scene_objects(mesh, name, name, max_triangles)
    elif hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        objects = [RawObject(name, np.asarray(mesh.vertices, np.float64).reshape(-1, 3),
                             np.asarray(mesh.faces, np.int64).reshape(-1, 3))]
    else:
        raise BadInput(f"{name}: {type(mesh).__name__} is not a mesh (expected a path, an object with vertices "
                       "and faces, or a trimesh.Scene)")
    objects = [obj for obj in objects if len(obj.faces)]
    if not objects:
        raise BadInput(f"{name}: contains no triangles")
    digest = hashlib.sha256()
    for obj in objects:
        check_coordinates(name, obj.vertices, "in memory" if obj.name == name else obj.name)
        if obj.faces.min() < 0 or obj.faces.max() >= len(obj.vertices):
            raise BadInput(f"{name}: triangle indices out of range ({obj.name})")
        digest.update(obj.vertices.tobytes() + np.asarray(obj.faces, np.int64).tobytes())
    return Source(name, digest.hexdigest()), objects


def place_objects(path, objects: list[RawObject], matrix, name) -> None:
    """Move one mesh's objects by ``matrix`` (None: where they are) and rename them after ``name`` (None:
    keep; one object takes the name, several become ``name/object``)."""
    if matrix is not None:
        matrix = np.asarray(matrix, np.float64)
        for obj in objects:
            obj.vertices = obj.vertices @ matrix[:3, :3].T + matrix[:3, 3]
            check_coordinates(path, obj.vertices, f"{obj.name}, transformed")
    if name is not None:
        for obj in objects:
            obj.name = name if len(objects) == 1 else f"{name}/{obj.name}"


def load_scene(meshes, weld_tol: float = DEFAULT_WELD_TOL, roles=None, max_triangles: int = MAX_TRIANGLES,
               transforms=None, names=None, progress=None) -> SceneMesh:
    """Load, flatten, weld (per object) and clean every input; the single entry point of the intake stage.

    ``meshes`` are paths of files trimesh reads, or in-memory meshes (objects with ``vertices``/``faces``).
    ``roles`` gives each mesh's role, ``"both"`` (default), ``"caster"`` or ``"receiver"``; every object of
    a mesh takes its role. ``transforms``: per mesh a (4, 4) world matrix applied to all its objects before
    welding, or None (a scene file's mesh transforms). ``names``: per mesh a name for its objects, or None
    (the file's own: its name, or its nodes'). More than ``max_triangles`` triangles in all (instanced nodes
    counted once each) are refused before the scene is expanded. ``progress(stage, done, total)`` hears of
    each mesh read and each object welded.
    """
    tell = progress or (lambda stage, done, total: None)
    if weld_tol < 0 or not np.isfinite(weld_tol):
        raise BadInput(f"weld tolerance {weld_tol}: must be a finite number >= 0")
    if not len(meshes):
        raise BadInput("no mesh given")
    roles = ["both"] * len(meshes) if roles is None else list(roles)
    if len(roles) != len(meshes) or any(role not in ROLE_FLAGS for role in roles):
        raise BadInput(f"roles {roles}: one of 'both', 'caster', 'receiver' per mesh")
    raw, sources, polygons, non_convex = [], [], 0, 0
    files = [Path(item) for item in meshes if isinstance(item, (str, Path))]
    if sum(path.stat().st_size for path in files if path.is_file()) >= compiled.PREFETCH_BYTES:
        compiled.prefetch(_load_weld_kernels)  # the kernels load while the files are read
    transforms = [None] * len(meshes) if transforms is None else list(transforms)
    names = [None] * len(meshes) if names is None else list(names)
    for index, (item, role) in enumerate(zip(meshes, roles)):
        tell("reading", index, len(meshes))
        if isinstance(item, (str, Path)):
            path = Path(item)
            raw.append((path, load_objects(path, max_triangles)))
            counted, bent = count_polygons(path)
            polygons, non_convex = polygons + counted, non_convex + bent
            sources.append(Source(str(path.resolve()), sha256_of(path), role))  # valid from any directory
        else:
            source, objects = objects_in_memory(index, item, max_triangles)
            raw.append((Path(source.path), objects))
            sources.append(Source(source.path, source.sha256, role))
        place_objects(raw[-1][0], raw[-1][1], transforms[index], names[index])
    tell("reading", len(meshes), len(meshes))
    paths = [path for path, _ in raw]
    total = sum(len(obj.faces) for _, objects in raw for obj in objects)
    if total > max_triangles:
        raise BadInput(f"{paths[0]}: the inputs hold {total} triangles, more than the limit of {max_triangles} "
                       "(--max-triangles)")
    boxes = [bounds(obj.vertices) for _, objs in raw for obj in objs]
    low = np.min([box_low for box_low, _ in boxes], axis=0)
    high = np.max([box_high for _, box_high in boxes], axis=0)
    scale = float(np.linalg.norm(high - low))  # the diagonal of all inputs together
    largest = float(np.abs(np.concatenate([low, high])).max())
    if scale < MIN_SCENE_SIZE or scale < MIN_RELATIVE_SIZE * largest:
        raise BadInput(f"{paths[0]}: the scene is {scale:g} across at coordinates up to {largest:g}; svkit needs "
                       f"a size of at least {MIN_SCENE_SIZE:g} and {MIN_RELATIVE_SIZE:g} of the largest coordinate")
    tolerance = weld_tol * scale
    area_epsilon = 1e-14 * scale * scale
    report = IntakeReport(weld_tol=weld_tol, weld_tolerance=tolerance, polygons_triangulated=polygons,
                          non_convex_polygons=non_convex)
    vertex_blocks, face_blocks, id_blocks, names, object_roles = [], [], [], [], []
    offset = 0
    object_count, welded = sum(len(objects) for _, objects in raw), 0
    with compiled.for_scene(total):  # each object welded and cleaned as its whole scene's size would be
        for (_, objects), role in zip(raw, roles):
            while objects:  # each raw object is released once welded: peak memory is one copy, not two
                tell("welding", welded, object_count)
                welded += 1
                obj = objects.pop(0)
                report.triangles_in += len(obj.faces)
                report.vertices_in += len(obj.vertices)
                vertices, faces = weld(obj.vertices, obj.faces, tolerance)
                name = obj.name
                del obj
                keep, collapsed, zero_area = clean_triangles(vertices, faces, area_epsilon)
                report.collapsed_triangles += collapsed
                report.zero_area_triangles += zero_area
                if collapsed or zero_area:
                    faces = faces[keep]
                if not len(faces):
                    continue
                report.duplicate_triangles += count_duplicate_triangles(faces)
                faces += offset  # weld returned a fresh array
                vertex_blocks.append(vertices)
                face_blocks.append(faces)
                id_blocks.append(np.full(len(faces), len(names), np.int32))
                names.append(name)
                object_roles.append(ROLE_FLAGS[role])
                offset += len(vertices)
    tell("welding", object_count, object_count)
    if not face_blocks:
        raise BadInput(f"{paths[0]}: every triangle is degenerate (collapsed or zero-area)")
    report.objects = len(names)
    vertices = vertex_blocks[0] if len(vertex_blocks) == 1 else np.concatenate(vertex_blocks)
    faces = face_blocks[0] if len(face_blocks) == 1 else np.concatenate(face_blocks)
    report.welded_vertices = len(vertices)
    return SceneMesh(vertices, faces, np.concatenate(id_blocks), names, sources, report,
                     np.array(object_roles, np.uint8))
