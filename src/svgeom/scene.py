"""svkit scene files (``*.toml``, docs/SCENES.md): meshes with roles and transforms, lights, cameras, and the
bake and render settings — everything ``svkit bake --scene``, ``svkit render --scene`` and ``svkit demo``
need, in one file a person writes by hand.

``read_scene`` validates every key as it reads it: a missing, unknown or malformed key is one ``BadInput``
line naming the file, the key (``lights[1].outer_cone_deg``) and the problem. ``Scene.to_toml`` writes the
same structure back (``read_scene`` of it gives an equal scene). Render settings are kept as the strings
the file gives; svrender checks them against its own lists (``svrender.scene_settings``), since svgeom knows
no GL.
"""

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .errors import BadInput
from .gltf_scene import SceneCamera
from .intake import ROLE_FLAGS, SceneMesh, Source, load_scene, sha256_of
from .lights import DEFAULT_OUTER_CONE, Light
from .options import BakeOptions

LIGHT_KINDS = ("point", "directional", "spot")
DEFAULT_SIZE = (960, 540)
DEFAULT_FOV = 45.0
#: The role a bake records for the scene file itself among its inputs: its hash covers the transforms.
SCENE_ROLE = "scene"


@dataclass(frozen=True, eq=False)
class MeshEntry:
    """One mesh of the scene: its file (absolute once read), role, transform parts and object name."""

    path: str
    role: str = "both"
    translate: tuple = (0.0, 0.0, 0.0)
    rotate_deg: tuple = (0.0, 0.0, 0.0)  # about X, then Y, then Z (R = Rz · Ry · Rx)
    scale: tuple = (1.0, 1.0, 1.0)
    matrix: tuple | None = None  # 16 numbers, row-major; replaces translate / rotate_deg / scale
    name: str | None = None

    @property
    def world(self) -> np.ndarray | None:
        """(4, 4) world matrix, or None where the entry does not move the mesh."""
        if self.matrix is not None:
            return np.asarray(self.matrix, np.float64).reshape(4, 4)
        if self.translate == (0.0, 0.0, 0.0) and self.rotate_deg == (0.0, 0.0, 0.0) and self.scale == (1.0,) * 3:
            return None
        x, y, z = np.radians(self.rotate_deg)
        rx = np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])
        ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
        rz = np.array([[np.cos(z), -np.sin(z), 0], [np.sin(z), np.cos(z), 0], [0, 0, 1]])
        world = np.eye(4)
        world[:3, :3] = rz @ ry @ rx * np.asarray(self.scale)[None, :]
        world[:3, 3] = self.translate
        return world

    def __eq__(self, other):
        return isinstance(other, MeshEntry) and all(getattr(self, f.name) == getattr(other, f.name)
                                                    for f in fields(self))


@dataclass(frozen=True)
class RenderSettings:
    """``[render]``: image size, camera name (None: the first camera, or svkit's default camera when the
    scene has none), counting method, backend and depth mode (checked by svrender)."""

    size: tuple = DEFAULT_SIZE
    camera: str | None = None
    method: str = "auto"
    backend: str = "stencil"
    depth: str = "auto"


@dataclass(eq=False)
class Scene:
    path: Path | None
    meshes: list[MeshEntry]
    lights: list[Light]
    cameras: list[SceneCamera] = field(default_factory=list)
    render: RenderSettings = field(default_factory=RenderSettings)
    options: BakeOptions = field(default_factory=BakeOptions)
    description: str = ""

    def __eq__(self, other):
        return (isinstance(other, Scene) and self.meshes == other.meshes and self.lights == other.lights
                and [_camera_record(c) for c in self.cameras] == [_camera_record(c) for c in other.cameras]
                and self.render == other.render and self.options == other.options
                and self.description == other.description)

    def load(self) -> SceneMesh:
        """The scene's meshes loaded, transformed, welded and cleaned; the scene file itself is recorded among
        the sources (role ``scene``), so that a bake notices when its transforms change."""
        scene = load_scene([m.path for m in self.meshes], self.options.weld_tol, [m.role for m in self.meshes],
                           self.options.max_triangles, [m.world for m in self.meshes],
                           [m.name for m in self.meshes])
        if self.path is not None:
            scene.sources.append(Source(str(Path(self.path).resolve()), sha256_of(self.path), SCENE_ROLE))
        return scene

    def camera(self, which: str | None = None) -> SceneCamera | None:
        """The camera named ``which`` (or its index), else ``[render].camera``, else the first; None when the
        scene has no camera and none is asked for."""
        which = self.render.camera if which is None else which
        if which is None:
            return self.cameras[0] if self.cameras else None
        for index, camera in enumerate(self.cameras):
            if camera.name == which or str(index) == which:
                return camera
        names = ", ".join(f"{i}: {c.name}" for i, c in enumerate(self.cameras)) or "none"
        raise BadInput(f"{self.path}: no camera {which!r} (cameras: {names})")

    def to_toml(self) -> str:
        """The scene as a scene file (paths as absolute as they were read)."""
        lines = [f"description = {_toml(self.description)}", ""]
        defaults = BakeOptions()
        bake = {f.name: getattr(self.options, f.name) for f in fields(BakeOptions)
                if getattr(self.options, f.name) != getattr(defaults, f.name)}
        lines += _table("bake", bake)
        render = {key: value for key, value in vars(self.render).items() if value is not None}
        lines += _table("render", {**render, "size": list(render["size"])})
        for mesh in self.meshes:
            record = {"path": mesh.path, "role": mesh.role, "name": mesh.name}
            if mesh.matrix is not None:
                record["matrix"] = list(mesh.matrix)
            else:
                record.update(translate=list(mesh.translate), rotate_deg=list(mesh.rotate_deg), scale=list(mesh.scale))
            lines += _table("[meshes]", {k: v for k, v in record.items() if v is not None})
        for light in self.lights:
            lines += _table("[lights]", _light_record(light))
        for camera in self.cameras:
            lines += _table("[cameras]", {k: v for k, v in _camera_record(camera).items() if v is not None})
        return "\n".join(lines)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def _table(name: str, record: dict) -> list[str]:
    return [f"[{name}]", *(f"{key} = {_toml(value)}" for key, value in record.items()), ""]


def _light_record(light: Light) -> dict:
    record = {"kind": light.kind}
    if light.directional:
        record["toward"] = list(light.homogeneous[:3])
    else:
        record["position"] = list(light.position)
    if light.is_spot:
        record.update(direction=list(light.spot_axis), outer_cone_deg=math.degrees(light.outer_cone),
                      inner_cone_deg=math.degrees(light.inner_cone))
    record.update(color=list(light.color), intensity=light.intensity)
    if light.range is not None:
        record["range"] = light.range
    if light.name:
        record["name"] = light.name
    return record


def _camera_record(camera: SceneCamera) -> dict:
    return {"name": camera.name, "eye": [float(x) for x in camera.eye], "target": [float(x) for x in camera.target],
            "up": [float(x) for x in camera.up], "fov": float(camera.fov),
            "near": None if camera.near is None else float(camera.near)}


class _Table:
    """One TOML table being read: every value taken names its key on error; unknown keys are errors."""

    def __init__(self, path, where: str, values):
        if not isinstance(values, dict):
            raise BadInput(f"{path}: {where}: expected a table")
        self.path, self.where, self.values, self.used = path, where, values, set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, problem: str):
        raise BadInput(f"{self.path}: {self.key(name)}: {problem}")

    def take(self, name: str, kind, default=...):
        self.used.add(name)
        if name not in self.values:
            if default is ...:
                self.fail(name, "missing")
            return default
        value = self.values[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind in (int, float) and isinstance(value, bool)):
            self.fail(name, f"expected {_KIND_NAMES.get(kind, kind.__name__)}, got {value!r}")
        if kind is float and not math.isfinite(value):
            self.fail(name, f"must be finite, got {value!r}")
        return value

    def numbers(self, name: str, count: int, default=...):
        value = self.take(name, list, default)
        if value is default:
            return default
        if len(value) != count or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            self.fail(name, f"expected {count} numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            self.fail(name, "numbers must be finite")
        return tuple(float(v) for v in value)

    def done(self) -> None:
        unknown = sorted(set(self.values) - self.used)
        if unknown:
            self.fail(unknown[0], "unknown key")


_KIND_NAMES = {float: "a number", int: "a whole number", str: "a string", bool: "true or false", list: "a list",
               dict: "a table"}


def _tables(path, document: _Table, name: str) -> list[_Table]:
    entries = document.take(name, list, [])
    return [_Table(path, f"{document.key(name)}[{i}]", entry) for i, entry in enumerate(entries)]


def _read_mesh(path: Path, table: _Table) -> MeshEntry:
    mesh_path = table.take("path", str)
    resolved = (path.parent / mesh_path).resolve() if not Path(mesh_path).is_absolute() else Path(mesh_path)
    role = table.take("role", str, "both")
    if role not in ROLE_FLAGS:
        table.fail("role", f"expected one of {', '.join(ROLE_FLAGS)}, got {role!r}")
    matrix = table.numbers("matrix", 16, None)
    parts = {"translate": table.numbers("translate", 3, None), "rotate_deg": table.numbers("rotate_deg", 3, None)}
    scale = table.values.get("scale", 1.0)
    table.used.add("scale")
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        scale = (float(scale),) * 3
    elif isinstance(scale, list):
        scale = table.numbers("scale", 3)
    else:
        table.fail("scale", f"expected a number or 3 numbers, got {scale!r}")
    if not all(math.isfinite(s) and s != 0 for s in scale):
        table.fail("scale", "must be finite and non-zero")
    if matrix is not None:
        if any(parts.values()) or "scale" in table.values:
            table.fail("matrix", "give either matrix or translate / rotate_deg / scale, not both")
        if matrix[12:] != (0.0, 0.0, 0.0, 1.0) or abs(np.linalg.det(np.reshape(matrix, (4, 4))[:3, :3])) < 1e-300:
            table.fail("matrix", "must be an invertible affine matrix (row-major, last row 0, 0, 0, 1)")
    name = table.take("name", str, None)
    table.done()
    return MeshEntry(str(resolved), role, parts["translate"] or (0.0, 0.0, 0.0),
                     parts["rotate_deg"] or (0.0, 0.0, 0.0), scale, matrix, name)


def _read_light(table: _Table) -> Light:
    kind = table.take("kind", str)
    if kind not in LIGHT_KINDS:
        table.fail("kind", f"expected one of {', '.join(LIGHT_KINDS)}, got {kind!r}")
    details = {"color": table.numbers("color", 3, (1.0, 1.0, 1.0)), "intensity": table.take("intensity", float, 1.0),
               "range": table.take("range", float, None), "name": table.take("name", str, "")}
    for key, check, problem in (("color", min(details["color"]) >= 0, "components must be >= 0"),
                                ("intensity", details["intensity"] >= 0, "must be >= 0"),
                                ("range", details["range"] is None or details["range"] > 0, "must be > 0")):
        if not check:
            table.fail(key, problem)
    if kind == "directional":
        toward = table.numbers("toward", 3)
        if not any(toward):
            table.fail("toward", "must not be zero")
        table.done()
        return Light.directional_toward(toward, **details)
    position = table.numbers("position", 3)
    if kind == "point":
        table.done()
        return Light.point(position, **details)
    direction = table.numbers("direction", 3)
    if not any(direction):
        table.fail("direction", "must not be zero")
    outer = table.take("outer_cone_deg", float, math.degrees(DEFAULT_OUTER_CONE))
    inner = table.take("inner_cone_deg", float, 0.0)
    if not 0 < outer <= 90:
        table.fail("outer_cone_deg", f"must be in (0, 90], got {outer:g}")
    if not 0 <= inner < outer:
        table.fail("inner_cone_deg", f"must be >= 0 and below outer_cone_deg ({outer:g}), got {inner:g}")
    table.done()
    return Light.spot(position, direction, math.radians(outer), math.radians(inner), **details)


def _read_camera(table: _Table, index: int) -> SceneCamera:
    name = table.take("name", str, f"camera {index}")
    eye, target = table.numbers("eye", 3), table.numbers("target", 3)
    up = table.numbers("up", 3, (0.0, 1.0, 0.0))
    fov = table.take("fov", float, DEFAULT_FOV)
    near = table.take("near", float, None)
    if not 0 < fov < 180:
        table.fail("fov", f"must be in (0, 180) degrees, got {fov:g}")
    if near is not None and not near > 0:
        table.fail("near", f"must be > 0, got {near:g}")
    if eye == target:
        table.fail("target", "coincides with the eye")
    table.done()
    return SceneCamera(name, np.array(eye), np.array(target), np.array(up), fov, near)


def _read_render(table: _Table) -> RenderSettings:
    size = table.take("size", list, list(DEFAULT_SIZE))
    if len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 16384 for v in size):
        table.fail("size", f"expected [width, height], whole numbers in 1..16384, got {size!r}")
    settings = RenderSettings(tuple(size), table.take("camera", str, None), table.take("method", str, "auto"),
                              table.take("backend", str, "stencil"), table.take("depth", str, "auto"))
    table.done()
    return settings


def _read_options(table: _Table) -> BakeOptions:
    values = {}
    for option in fields(BakeOptions):
        kind = {bool: bool, int: int, float: float}[type(option.default)]
        if option.name in table.values:
            values[option.name] = table.take(option.name, kind)
    table.done()
    try:
        return BakeOptions(**values)
    except BadInput as error:
        raise BadInput(f"{table.path}: {table.where}: {error}") from None


def read_scene(path) -> Scene:
    """Read and validate a scene file (see the module docstring); mesh paths are relative to the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BadInput(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise BadInput(f"{path}: cannot read scene file ({error})") from None
    try:
        values = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise BadInput(f"{path}: not valid TOML ({error})") from None
    return scene_from_table(path, values)


def scene_from_table(path, values: dict, where: str = "", own_keys: tuple = ()) -> Scene:
    """A ``Scene`` from a parsed table of the scene-file schema, found in file ``path`` at ``where`` (""
    for a whole scene file; ``scenes[2]`` for a batch manifest's entry). ``own_keys`` are the caller's
    keys at that level, left to it (they are not unknown)."""
    path = Path(path)
    document = _Table(path, where, values)
    document.used.update(own_keys)
    description = document.take("description", str, "")
    meshes = [_read_mesh(path, table) for table in _tables(path, document, "meshes")]
    if not meshes:
        document.fail("meshes", "the scene needs at least one [[meshes]] entry")
    lights = [_read_light(table) for table in _tables(path, document, "lights")]
    cameras = [_read_camera(table, i) for i, table in enumerate(_tables(path, document, "cameras"))]
    render = _read_render(_Table(path, document.key("render"), document.take("render", dict, {})))
    options = _read_options(_Table(path, document.key("bake"), document.take("bake", dict, {})))
    document.done()
    scene = Scene(path if not where else None, meshes, lights, cameras, render, options, description)
    if render.camera is not None:
        scene.camera()  # an unknown [render].camera is a problem of the file, found now
    return scene


def write_scene(scene: Scene, path) -> None:
    """Write ``scene`` as a scene file, atomically."""
    from .bakefile import write_atomic  # noqa: PLC0415  (bakefile imports the volume machinery)

    write_atomic(path, scene.to_toml().encode("utf-8"))
