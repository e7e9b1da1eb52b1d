"""``render(bake, camera) -> RenderResult``: draw a bake the way an engine would, and say what it cost.

A ``Renderer`` uploads a bake's scene once and holds what every technique shares (context, programs,
targets, queries); the techniques — stencil shadow volumes (``volumeshadows``), shadow maps, planar
shadows — draw frames on it. ``RenderResult`` is what a frame gives back.

Mask convention (``--mask``): (H, W) uint8, row 0 at the top; 255 where no scene triangle is visible,
1 where light 0's count is non-zero (> 0 whenever the method is valid; a negative count, from z-pass used
where it is not valid, is also marked shadowed), 0 where it is 0. Stencil counts are the count modulo 256.
"""

from dataclasses import dataclass

import numpy as np

from svgeom.errors import BadInput

from . import passes
from .camera import Camera, default_camera
from .context import Targets, get_context, gl_info
from .stats import RenderStats

BACKENDS = ("stencil", "counter")
STENCIL_RANGE = 256


@dataclass
class RenderResult:
    image: np.ndarray  # (H, W, 3) uint8
    mask: np.ndarray  # (H, W) uint8: 255 no geometry, 1 shadowed from light 0, 0 lit
    counts: np.ndarray  # (H, W) int32: light 0's count (mod 256 for the stencil backend)
    coverage: np.ndarray  # (H, W) bool: a scene triangle is visible
    stats: RenderStats


def make_mask(counts: np.ndarray | None, coverage: np.ndarray) -> np.ndarray:
    """255 where no geometry, else 1 where the count is non-zero (no light drawn: every count is 0)."""
    if counts is None:
        counts = np.zeros(coverage.shape, np.int32)
    return np.where(coverage, (counts != 0).astype(np.uint8), np.uint8(255)).astype(np.uint8)


#: ``depth`` of ``Renderer``: how the shadow-volume passes get their depth. "snapped": from the snapped
#: triangle that decides coverage (``shaders.SNAPPED_GEOMETRY``), for rasterisers that snap coverage but
#: not depth; "rasterised": the rasteriser's own; "auto": snapped exactly on llvmpipe.
DEPTH_MODES = ("auto", "snapped", "rasterised")
#: GL_RENDERER substrings of the rasterisers known to build depth from unsnapped positions.
SNAPPING_RASTERISERS = ("llvmpipe",)


def snapped_depth_wanted(depth: str) -> bool:
    if depth not in DEPTH_MODES:
        raise BadInput(f"depth {depth!r}: expected one of {', '.join(DEPTH_MODES)}")
    if depth == "auto":
        renderer = gl_info()["GL_RENDERER"].lower()
        return any(name in renderer for name in SNAPPING_RASTERISERS)
    return depth == "snapped"


class Renderer:
    """What every technique drawing one bake shares: the GL context, the programs, the render targets, the
    scene's buffers and the timer queries; ``begin_frame`` starts an image of any technique, ``render`` one
    of stencil shadow volumes. Use as a context manager or call ``release``.

    ``depth`` (``DEPTH_MODES``) picks the pipeline of the shadow-volume passes; the other techniques always
    use the standard one."""

    def __init__(self, bake, depth: str = "auto", progress=None):
        """``progress(stage, done, total)``: told of each pass drawn — depth, then per light fill, count and
        lit, then the read-back (a terminal's progress bar moves within one light's frame too)."""
        if not len(bake.faces):
            raise BadInput("bake has no scene triangles to render")
        self.bake = bake
        self.progress = progress or (lambda stage, done, total: None)
        self.ctx = get_context()
        self.programs = _programs(self.ctx, False)
        self.volume_programs = _programs(self.ctx, True) if snapped_depth_wanted(depth) else self.programs
        self.last_programs = self.programs
        self.scene = passes.GpuScene(self.ctx, bake.vertices, bake.faces, bake.object_ids)
        self._targets = None
        self.queries = {}
        self._shadow_volumes = None  # the volumes technique of ``render``, built on first use

    @property
    def depth(self) -> str:
        """The depth mode the shadow-volume passes run with: "snapped" or "rasterised" (``auto`` resolved)."""
        return "snapped" if self.volume_programs.snapped else "rasterised"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def targets(self, width: int, height: int) -> Targets:
        if self._targets is None or (self._targets.width, self._targets.height) != (width, height):
            if self._targets is not None:
                self._targets.release()
            self._targets = Targets(self.ctx, width, height)
        return self._targets

    def release(self):
        if self._shadow_volumes is not None:
            self._shadow_volumes.release()
            self._shadow_volumes = None
        self.scene.release()
        if self._targets is not None:
            self._targets.release()
            self._targets = None
        for query in self.queries.values():
            getattr(query, "release", lambda: None)()
        self.queries.clear()

    def begin_frame(self, camera: Camera | None, lights, clip=None, programs=None):
        """(camera, light indices, Frame) for one image of any technique: the default camera if none,
        every light if none, validated indices, targets of the camera's size; drawn with ``programs``
        (default: the standard pipeline), which ``last_programs`` then remembers for passes that must
        match this frame's depth."""
        bake = self.bake
        if not bake.volumes:
            raise BadInput("bake has no lights")
        camera = camera or default_camera(bake)
        lights = list(range(len(bake.volumes))) if lights is None else [int(i) for i in lights]
        for i in lights:
            if not 0 <= i < len(bake.volumes):
                raise BadInput(f"light index {i} out of range (the bake has {len(bake.volumes)} lights)")
        targets = self.targets(camera.width, camera.height)
        self.last_programs = programs or self.programs
        frame = passes.Frame(self.ctx, targets, self.last_programs, camera.mvp(), camera.eye, camera.near_slab(),
                             camera.near, self.queries, None if clip is None else np.asarray(clip, np.float64))
        return camera, lights, frame

    def render(self, camera: Camera | None = None, method: str = "auto", backend: str = "stencil",
               lights=None, **options) -> RenderResult:
        """A frame of stencil shadow volumes (``volumeshadows.VolumeShadows.render``, whose options these
        are); the volumes' GPU buffers and method choices are kept for the next frame."""
        if self._shadow_volumes is None:
            from .volumeshadows import VolumeShadows  # noqa: PLC0415  (that module builds on this one)

            self._shadow_volumes = VolumeShadows(self)
        return self._shadow_volumes.render(camera, lights, method=method, backend=backend, **options)


def light_color(order: int, n: int):
    """Every light the same colour, so an image with more lights is never darker anywhere."""
    return (0.8, 0.8, 0.76)


_PROGRAMS = {}


def _programs(ctx, snapped: bool):
    key = (id(ctx), snapped)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = passes.Programs(ctx, snapped)
    return _PROGRAMS[key]


def render(bake, camera: Camera | None = None, method: str = "auto", backend: str = "stencil", lights=None,
           depth: str = "auto", **options) -> RenderResult:
    """Render one frame of ``bake`` (see ``Renderer.render``); GPU resources are released afterwards."""
    with Renderer(bake, depth) as renderer:
        return renderer.render(camera, method, backend, lights, **options)
