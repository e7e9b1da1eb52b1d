"""The seed's three passes per light, plus the fill measurement, on GPU objects made once per bake.

1. ``depth_ambient``: depth test ``<``, depth writes on, ambient colour; clears colour, depth and stencil.
2. count, colour and depth writes off, depth test on, both faces drawn:
   * ``stencil``: two-sided stencil ops with INCR_WRAP/DECR_WRAP; z-pass: front +1 / back −1 on depth
     pass; z-fail: back +1 / front −1 on depth fail. A range of multiplicity m is drawn as m instances of
     itself (one draw call per range, or per batch of it on the snapped pipeline: ``_batches``), so every
     triangle counts m times.
   * ``counter``: signed multiplicities (per triangle, from a storage buffer) added into an R32F target
     with additive blending — no 8-bit wrap. z-pass keeps fragments passing ``<``; z-fail keeps exactly
     the complement, ``>=`` (a blended fragment must pass the depth test, so "depth fail" is expressed as
     the opposite test). One draw per depth-clamp state (and batch).
   Depth clamp and clipping per range, stencil ops and the counter's test: the method's
   ``counting.CountingMethod``. On the snapped pipeline, z-fail's light caps wholly beyond the near plane
   and its sides and dark caps wholly behind the visible surfaces are drawn depth-free
   (``DrawRange.depth_free``: the test NEVER for the stencil, ALWAYS for the counter).
3. ``lit``: diffuse + specular added (blend ONE, ONE) where the count is 0: on the standard pipeline the
   scene again, depth test ``==`` against the depth pass (the same triangles through the same pipeline);
   on the snapped one deferred, one triangle over the screen shading what the depth pass kept.
Every pass sets its state through ``gl_pass``; the frame's ``programs`` are the standard or the snapped
pipeline (``Renderer(depth=...)``).
``fill``: the same volume draws with the depth test off, under a samples query, adding |m| into an R32F
target: the samples are the fragments rasterised once each, the target's sum the fragments rasterised with
multiplicity (what the stencil path costs), and its per-pixel value an upper bound on |count| there — a
pixel where that bound is below 256 cannot wrap the 8-bit stencil.
"""

import time
from contextlib import contextmanager
from dataclasses import dataclass

import moderngl
import numpy as np

from svgeom.lights import Light

from . import rawgl, shaders
from .counting import COUNTING
from .drawlist import DrawList
from .stats import PassStats

AMBIENT = (0.22, 0.22, 0.25)
BACKGROUND = (0.10, 0.11, 0.13)


class Programs:
    """The four programs of the stencil shadow-volume passes, in one of two pipelines: the standard one
    (one shared vertex shader, the rasteriser's own depth) or the snapped one (``shaders.SNAPPED_*``: depth
    written from the snapped triangle that decides coverage). ``snapped`` says which."""

    def __init__(self, ctx, snapped: bool = False):
        self.snapped = snapped
        #: GL_MAX_VIEWPORT_DIMS: how wide the snapped pipeline's viewport may be (``raster_viewport``).
        self.largest_viewport = tuple(ctx.info["GL_MAX_VIEWPORT_DIMS"])

        def build(source, depth_free=False):
            if snapped:
                geometry = shaders.SNAPPED_GEOMETRY_COUNTER if source is shaders.COUNTER else shaders.SNAPPED_GEOMETRY
                return ctx.program(vertex_shader=shaders.SNAPPED_VERTEX, geometry_shader=geometry,
                                   fragment_shader=shaders.fragment(source, True, depth_free))
            return ctx.program(vertex_shader=shaders.VERTEX, fragment_shader=shaders.fragment(source, False))

        self.ambient = build(shaders.AMBIENT)
        self.lit = build(shaders.LIT)
        self.stencil = build(shaders.STENCIL_COUNT)
        self.counter = build(shaders.COUNTER)
        #: The snapped pipeline's lit pass, deferred (``shaders.LIT_DEFERRED``), and the one triangle over the
        #: screen it draws; None on the standard pipeline, whose lit pass draws the scene (``lit``).
        self.lit_deferred = self.over_screen = None
        #: The snapped count programs for depth-free ranges (``DrawRange.depth_free``); None on the standard one.
        self.stencil_free = self.counter_free = None
        if snapped:
            self.stencil_free, self.counter_free = (build(source, depth_free=True)
                                                    for source in (shaders.STENCIL_COUNT, shaders.COUNTER))
            self.lit_deferred = ctx.program(vertex_shader=shaders.DEFERRED_VERTEX, fragment_shader=shaders.LIT_DEFERRED)
            self.over_screen = ctx.vertex_array(self.lit_deferred, [])


_DOUBLE_MATRIX = 0x8F48  # GL_DOUBLE_MAT4


def set_uniform(program, name, value):
    if name in program:
        member = program[name]
        if isinstance(value, np.ndarray) and value.shape == (4, 4):
            dtype = np.float64 if member.gl_type == _DOUBLE_MATRIX else np.float32
            member.write(np.ascontiguousarray(value.T, dtype).tobytes())  # column-major
        else:
            member.value = value


class VertexArrays:
    """Vertex arrays of one set of buffers, made on first use for each program that draws them."""

    def __init__(self, ctx, attributes, index_buffer):
        self.ctx, self.attributes, self.index_buffer = ctx, attributes, index_buffer
        self.arrays = {}

    def __call__(self, program):
        if program.glo not in self.arrays:
            names = set(program)
            attributes = [a for a in self.attributes if a[2] in names]
            self.arrays[program.glo] = self.ctx.vertex_array(program, attributes, self.index_buffer)
        return self.arrays[program.glo]

    def release(self):
        for array in self.arrays.values():
            array.release()
        self.arrays.clear()


class GpuScene:
    """The extended vertex buffer (2N × vec4: w = 1 then w = 0), the scene's index buffer, and per-face data."""

    def __init__(self, ctx, vertices: np.ndarray, faces: np.ndarray, object_ids: np.ndarray):
        vertices = np.asarray(vertices, np.float64)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        n = self.vertex_count = len(vertices)
        extended = np.zeros((2 * n, 4), np.float32)
        extended[:n, :3], extended[:n, 3] = vertices, 1.0
        extended[n:, :3] = vertices
        self.vbo = ctx.buffer(extended.tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(faces, np.uint32).tobytes())
        a, b, c = (vertices[faces[:, k]] for k in range(3))
        normal = np.cross(b - a, c - a)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        face_data = np.concatenate([normal, np.asarray(object_ids, np.float64).reshape(-1, 1)], axis=1)
        self.face_ssbo = ctx.buffer(np.ascontiguousarray(face_data, np.float32).tobytes() or b"\0" * 16)
        self.n_faces = len(faces)
        self.arrays = VertexArrays(ctx, [(self.vbo, "4f", "in_vert")], self.ibo)

    def release(self):
        self.arrays.release()
        for obj in (self.vbo, self.ibo, self.face_ssbo):
            obj.release()


class GpuVolume:
    """One light's draw list on the GPU: index buffer and per-triangle signed multiplicities."""

    def __init__(self, ctx, scene: GpuScene, drawlist: DrawList, moved=None, *, moved_of: "GpuVolume | None" = None):
        """``moved`` (2N, 4): the positions of the extended buffer's copies that near or clamp planes move
        (w = 2), 0 elsewhere (``renderer.moved_positions``); None: nothing moves. ``moved_of``: another
        volume of the same light whose moved positions this one shares (and does not release)."""
        self.drawlist = drawlist
        self.ibo = ctx.buffer(drawlist.indices.tobytes() or b"\0" * 12)
        self.mult_ssbo = ctx.buffer(np.ascontiguousarray(drawlist.signed, np.int32).tobytes() or b"\0" * 4)
        if moved_of is not None:
            self.clamp_vbo, self._owns_moved = moved_of.clamp_vbo, False
        else:
            if moved is None:
                moved = np.zeros((2 * scene.vertex_count, 4), np.float32)
            self.clamp_vbo, self._owns_moved = ctx.buffer(np.ascontiguousarray(moved, np.float32).tobytes()), True
        self.arrays = VertexArrays(ctx, [(scene.vbo, "4f", "in_vert"), (self.clamp_vbo, "4f", "in_moved")],
                                    self.ibo)
        self._view = None  # (arrays, index buffer, multiplicities) for ``in_view``, made on first use

    def in_view(self, keep: np.ndarray, depth_free: np.ndarray | None = None) -> "VolumeInView":
        """The triangles ``keep`` (K,) marks (``DrawList.in_view``, with its ``depth_free``), written to index
        and multiplicity buffers this volume keeps for them (rewritten by each call: the last one's view is
        the one drawn)."""
        drawlist = self.drawlist.in_view(keep, depth_free)
        if self._view is None:
            ctx, attributes = self.arrays.ctx, self.arrays.attributes
            ibo, mult = ctx.buffer(reserve=max(self.ibo.size, 12)), ctx.buffer(reserve=max(self.mult_ssbo.size, 4))
            self._view = VertexArrays(ctx, attributes, ibo), ibo, mult
        arrays, ibo, mult = self._view
        if len(drawlist.indices):
            ibo.write(drawlist.indices.tobytes())
            mult.write(np.ascontiguousarray(drawlist.signed, np.int32).tobytes())
        return VolumeInView(drawlist, arrays, mult)

    def with_light_caps_depth_free(self) -> "VolumeInView":
        """The whole volume, its light caps depth-free (``DrawList.with_light_caps_depth_free``), drawn from
        its own buffers."""
        return VolumeInView(self.drawlist.with_light_caps_depth_free(), self.arrays, self.mult_ssbo)

    def without_roles(self, roles) -> "VolumeInView":
        """The whole volume but the ranges of ``roles`` (``DrawList.without_roles``), drawn from its own
        buffers."""
        return VolumeInView(self.drawlist.without_roles(roles), self.arrays, self.mult_ssbo)

    def release(self):
        self.arrays.release()
        for obj in (self.ibo, self.mult_ssbo, *((self.clamp_vbo,) if self._owns_moved else ())):
            obj.release()
        for obj in self._view or ():
            obj.release()
        self._view = None


@dataclass
class VolumeInView:
    """What the volume passes draw of a ``GpuVolume`` in one view: its draw list and buffers."""

    drawlist: DrawList
    arrays: VertexArrays
    mult_ssbo: object


@dataclass
class Frame:
    """What every pass of one image needs: context, targets, programs and the camera's uniforms."""

    ctx: object
    targets: object
    programs: Programs
    mvp: np.ndarray  # (4, 4) float64
    eye: np.ndarray
    near_slab: np.ndarray  # (4,) world plane, >= 0 between the eye and the near plane
    near: float  # the near plane's distance
    queries: dict
    scene_clip: np.ndarray | None = None  # (4,) world plane: scene passes keep only >= 0 (a mirror's clip)

    @property
    def snapped(self) -> bool:
        """The frame is drawn by the snapped pipeline (``shaders.SNAPPED_GEOMETRY``)."""
        return self.programs.snapped

    @property
    def raster_viewport(self) -> tuple[int, int, int, int]:
        """The GL viewport the snapped pipeline draws in (``raster_viewport``)."""
        return raster_viewport(self.targets.width, self.targets.height, self.programs.largest_viewport)

    @property
    def raster_window(self) -> np.ndarray:
        """Where the snapped geometry shader clips in this frame (``raster_window`` of ``raster_viewport``)."""
        return raster_window(self.targets.width, self.targets.height, self.raster_viewport)

    @property
    def w_min(self) -> float:
        """The clip-space w below which the snapped pipeline draws nothing (``W_MIN_FRACTION``)."""
        return W_MIN_FRACTION * self.near

    def query(self, name, samples=False):
        key = (name, samples)
        if key not in self.queries:
            self.queries[key] = self.ctx.query(samples=samples, time=True)
        return self.queries[key]


class Timed:
    """A pass's GPU time (time-elapsed query), wall time (bracketed by glFinish) and samples passed."""

    def __init__(self, frame: Frame, name: str, samples: bool = False):
        self.frame, self.query = frame, frame.query(name, samples)
        self.counts_samples = samples
        self.wall_ms = self.gpu_ms = 0.0
        self.samples = None

    def __enter__(self):
        self.frame.ctx.finish()
        self.started = time.perf_counter()
        self.query.__enter__()
        return self

    def __exit__(self, *exc):
        self.query.__exit__(*exc)
        self.frame.ctx.finish()
        self.wall_ms = (time.perf_counter() - self.started) * 1e3
        self.gpu_ms = self.query.elapsed / 1e6
        if self.counts_samples:
            self.samples = int(self.query.samples)
        return False

    def stats(self, name: str, draw_calls: int, **known) -> PassStats:
        """The pass's record: its timings with ``known`` (light, method, figures, ...)."""
        return PassStats(name, draw_calls, self.wall_ms, self.gpu_ms, **known)


KEEP_ALL = (0.0, 0.0, 0.0, 1.0)  # a clip "plane" that every vertex (w = 1 or 0) is on the kept side of


#: The snapped pipeline draws in a GL viewport this many times the view's width and height, centred on it
#: (``raster_viewport``), as far as the GL allows.
RASTER_SCALE = 4


def raster_viewport(width: int, height: int, largest: tuple[int, int]) -> tuple[int, int, int, int]:
    """(x, y, width, height): the GL viewport, ``RASTER_SCALE`` times a ``width`` × ``height`` view and centred on
    it (no wider than ``largest``, GL_MAX_VIEWPORT_DIMS, but never narrower than the view), that the snapped
    pipeline draws in. Why wider than the view: its geometry shader clips every triangle to the viewport,
    so that the rasteriser never clips (llvmpipe's clipper would cut a triangle at points off the snapped
    grid); clipping is most of that shader's cost, and a triangle the view's edge crosses but the wider
    viewport holds is drawn whole, the pixels beyond the framebuffer simply not there (zdm2's view, z-fail:
    29% -> 10% of the count pass's triangles clipped). Pixels are where they were: the shader snaps in the
    view's pixels (``u_viewport``) and emits in the wider viewport's (``u_raster``), integer offsets apart."""
    wide = [min(RASTER_SCALE * size, limit) for size, limit in zip((width, height), largest)]
    pad = [max((w - size) // 2, 0) for w, size in zip(wide, (width, height))]
    return -pad[0], -pad[1], width + 2 * pad[0], height + 2 * pad[1]


def raster_window(width: int, height: int, viewport) -> np.ndarray:
    """(x0, y0, x1, y1): the GL ``viewport`` (x, y, width, height in pixels) shrunk by a quarter pixel on
    each side, in the normalised device coordinates of a ``width`` × ``height`` view (float64, rounded to
    float32 once as the uniform ``u_window``): where the snapped geometry shader clips
    (``shaders.SNAPPED_GEOMETRY``'s ``plane_value``), so that every pixel centre is kept and the
    rasteriser never clips."""
    x, y, wide, high = viewport
    size = np.array([width, height] * 2, np.float64)
    return np.array([x + 0.25, y + 0.25, x + wide - 0.25, y + high - 0.25]) / size * 2.0 - 1.0


#: The snapped pipeline draws nothing nearer the eye than this fraction of the near-plane distance
#: (clip-space w); only a volume passing that close to the eye could lose a crossing.
W_MIN_FRACTION = 1e-6


def _apply_raster_state(state, program, frame) -> None:
    """(depth clamp, near-slab clip) ``state`` (``CountingMethod.raster_state``) for the next draw. The
    clip plane is a uniform either way: the snapped pipeline's geometry shader clips by it and its fragment
    shader clamps depth, so no GL state is involved there. llvmpipe clips by a written gl_ClipDistance even
    with GL_CLIP_DISTANCE0 disabled, so the plane itself is switched too: everything passes (0, 0, 0, 1)."""
    set_uniform(program, "u_clip", tuple(float(x) for x in frame.near_slab) if state[1] else KEEP_ALL)
    if frame.snapped:
        set_uniform(program, "u_depth_clamp", int(state[0]))
        return
    rawgl.depth_clamp(state[0])
    rawgl.near_slab_clip(state[1])


#: Triangles (instances counted) a pass submits on the snapped pipeline before handing them to the
#: rasteriser (``_batches``); ``bench/batches.py`` compares sizes.
SNAPPED_BATCH_TRIANGLES = 16000


def _batches(frame: Frame, start: int, count: int, instances: int = 1):
    """[(first, size)]: a draw of triangles ``start`` .. ``start + count`` split, on the snapped pipeline, into
    draws of ``SNAPPED_BATCH_TRIANGLES // instances`` triangles (at least one), so that each batch is about
    that many triangles drawn, instances counted, for ``_HandOver`` to flush. llvmpipe runs a
    draw's vertex and geometry shaders on the thread that submits it and rasterises only what has been
    flushed: a pass drawn whole keeps its rasteriser threads waiting until the geometry shader has run over
    the whole pass; handed over in batches, they rasterise one while it runs on the next. Counts are sums
    over the triangles (wrapping 8-bit stencil increments, integer multiplicities added in float32), so no
    split changes a count. The standard pipeline, whose vertex work is small, draws each range whole."""
    if not frame.snapped:
        return [(start, count)]
    step = max(1, SNAPPED_BATCH_TRIANGLES // max(instances, 1))
    return [(first, min(step, start + count - first)) for first in range(start, start + count, step)]


class _HandOver:
    """Hands a snapped pass's draws to the rasteriser (``rawgl.flush``, glFlush) each time about
    ``SNAPPED_BATCH_TRIANGLES`` triangles (instances counted) have been submitted since the last flush —
    not after every draw: a pass of many small ranges (the demo's) would pay a flush for each. Does
    nothing on the standard pipeline."""

    def __init__(self, frame: Frame):
        self.snapped, self.pending = frame.snapped, 0

    def drawn(self, triangles: int) -> None:
        if not self.snapped:
            return
        self.pending += triangles
        if self.pending >= SNAPPED_BATCH_TRIANGLES:
            rawgl.flush()
            self.pending = 0


def _draw_batched(frame: Frame, arrays, program, start: int, count: int, hand_over: _HandOver,
                  instances: int = 1) -> int:
    """Draw triangles ``start`` .. ``start + count`` of ``arrays`` with ``program`` (``instances`` times
    each) in ``_batches``, ``u_first`` set to each batch's first triangle (where the program reads
    per-triangle data at ``u_first + gl_PrimitiveID``), each batch reported to ``hand_over``. Returns the
    draw calls."""
    pieces = _batches(frame, start, count, instances)
    for first, size in pieces:
        set_uniform(program, "u_first", int(first))
        arrays.render(moderngl.TRIANGLES, vertices=3 * size, first=3 * first, instances=instances)
        hand_over.drawn(size * instances)
    return len(pieces)


def _segments(drawlist: DrawList, method: str):
    """Maximal runs of consecutive ranges that share a raster state and depth-freedom (``DrawRange.depth_free``):
    [((state, depth free), start, count)]."""
    runs = []
    for r in drawlist.ranges_for(method):
        state = COUNTING[method].raster_state(r.role), r.depth_free
        if runs and runs[-1][0] == state and runs[-1][1] + runs[-1][2] == r.start:
            runs[-1][2] += r.count
        else:
            runs.append([state, r.start, r.count])
    return runs


def prepare_program(program, frame: Frame, light):
    """The per-frame uniforms every program reads: matrices, clip plane, the light (a ``Light`` or a
    4-vector) and its cone, and the snapped pipeline's viewport terms."""
    light = Light.parse(light)
    set_uniform(program, "u_mvp", frame.mvp)
    set_uniform(program, "u_clip", KEEP_ALL)
    set_uniform(program, "u_light", tuple(float(x) for x in light.homogeneous))
    cone = light.cone_uniforms()
    set_uniform(program, "u_spot_axis", cone[:3])
    set_uniform(program, "u_spot_cone", cone[3:])
    if frame.snapped:
        set_uniform(program, "u_inverse_mvp_d", np.linalg.inv(frame.mvp))
        set_uniform(program, "u_viewport", (float(frame.targets.width), float(frame.targets.height)))
        set_uniform(program, "u_raster", tuple(float(x) for x in frame.raster_viewport))
        set_uniform(program, "u_window", tuple(float(x) for x in frame.raster_window))
        set_uniform(program, "u_w_min", frame.w_min)
        set_uniform(program, "u_depth_clamp", 0)


def apply_scene_clip(program, frame: Frame) -> None:
    """Clip a *scene* draw by ``frame.scene_clip`` (the plane of a mirror, for the reflected frame).

    Only scene surfaces are clipped, never volume geometry: a shadow volume must stay whole for the counts
    at the surfaces that remain to be right. Every scene pass that tests depth ``==`` against the depth
    pass must call this too, so that it clips (and so rasterises) exactly as the depth pass did.
    """
    if frame.scene_clip is None:
        return
    set_uniform(program, "u_clip", tuple(float(x) for x in frame.scene_clip))
    if not frame.snapped:  # the snapped pipeline's geometry shader clips by u_clip itself
        rawgl.near_slab_clip(True)


#: ``gl_pass``'s blend modes: source and destination factors.
BLENDS = {"add": (moderngl.ONE, moderngl.ONE), "over": (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA)}


@contextmanager
def gl_pass(frame: Frame, target, program, light, *, color: bool = True, depth_write: bool = False,
            depth_test: str | None = "<", blend: str | None = None, scene: bool = False):
    """One pass's GL state, from a clean slate, and the program's per-frame uniforms.

    Binds ``target`` with the colour and depth write masks asked for, sets the depth test (``None``: off)
    and the blending (``BLENDS``: "add" for light passes adding up, "over" for a layer drawn over by its
    alpha; ``None``: none), never face culling, and prepares ``program`` for ``light``.
    A ``scene`` pass is clipped like the depth pass (``apply_scene_clip``), so that a pass testing depth
    ``==`` rasterises exactly what the depth pass did — by construction, not by remembering. On exit the
    raw state is reset (stencil, clip distance, depth clamp, front face), blending off, the depth test back
    to ``<``, and ``target``'s masks and viewport (the snapped pipeline's is wider, ``raster_viewport``) as
    they were — also where setting the pass up fails.
    """
    ctx = frame.ctx
    attachments = len(target.color_attachments)  # a shadow map's framebuffer is depth only
    masks, viewport = (target.color_mask, target.depth_mask), target.viewport
    try:
        rawgl.reset_state()
        if frame.snapped:
            target.viewport = frame.raster_viewport
        if attachments:
            target.color_mask = (color,) * 4 if attachments == 1 else ((color,) * 4,) * attachments
        target.depth_mask = depth_write
        target.use()  # moderngl applies a framebuffer's masks when it is bound
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        if depth_test is None:
            ctx.disable(moderngl.DEPTH_TEST)
        else:
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = depth_test
        if blend is not None:
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = BLENDS[blend]
            ctx.blend_equation = moderngl.FUNC_ADD
        prepare_program(program, frame, light)
        if scene:
            apply_scene_clip(program, frame)
        yield program
    finally:
        rawgl.reset_state()
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        if attachments:
            target.color_mask = masks[0]
        target.depth_mask = masks[1]
        target.viewport = viewport


def depth_ambient(frame: Frame, scene: GpuScene) -> PassStats:
    """Depth and ambient colour of the scene; on the snapped pipeline also each pixel's triangle and depth,
    for the deferred lit pass (``Targets.scene``; the clear's alpha 0 marks the background there)."""
    fbo = frame.targets.scene if frame.snapped else frame.targets.color
    with gl_pass(frame, fbo, frame.programs.ambient, (0, 0, 0, 1), depth_write=True, scene=True) as program:
        fbo.clear(*BACKGROUND, 0.0, depth=1.0)
        rawgl.clear_stencil(0)
        set_uniform(program, "u_ambient", AMBIENT)
        scene.face_ssbo.bind_to_storage_buffer(1)
        with Timed(frame, "depth", samples=True) as timed:
            draws = _draw_scene(frame, scene, program)
    return timed.stats("depth+ambient", draws, figures={"samples": timed.samples})


def _draw_scene(frame: Frame, scene: GpuScene, program) -> int:
    """Every scene triangle with ``program`` (batched on the snapped pipeline, ``_batches``; ``u_first``
    offsets the per-face data each batch reads). Returns the draw calls."""
    return _draw_batched(frame, scene.arrays(program), program, 0, scene.n_faces, _HandOver(frame))


@contextmanager
def _drawing(frame: Frame, program, depth_free: bool, twin, light, test: str | None, restore: str | None,
             **uniforms):
    """The program a count range is drawn with: ``program`` itself, or for a depth-free range
    (``DrawRange.depth_free``) its depth-free ``twin`` (``Programs.stencil_free``, ``counter_free``), prepared
    for this frame and ``light`` with the pass's own ``uniforms``, under the depth function ``test`` (NEVER
    or ALWAYS; None: the pass's depth test is off, left so), which becomes ``restore`` again after."""
    if not depth_free:
        yield program
        return
    prepare_program(twin, frame, light)
    for name, value in uniforms.items():
        set_uniform(twin, name, value)
    if test is not None:
        frame.ctx.depth_func = test
    try:
        yield twin
    finally:
        if test is not None:
            frame.ctx.depth_func = restore


def _draw_counter(frame: Frame, volume: GpuVolume, method: str, name: str, absolute: bool, sign: float,
                  depth_test: str | None = None):
    """Draw every range of ``method`` with the counter program, one draw per raster state (and batch,
    ``_batches``); each triangle adds its multiplicity (``absolute``: its magnitude, for fill) times
    ``sign``. A depth-free range (``DrawRange.depth_free``: z-fail's triangles that fail the depth test
    wherever they are drawn) is drawn with ``Programs.counter_free`` and the pass's ``depth_test``
    (None: off) turned to ALWAYS: it adds everywhere, as the test would have let it. Returns (draws, timing)."""
    program, programs = frame.programs.counter, frame.programs
    uniforms = {"u_absolute": int(absolute), "u_sign": sign}
    for key, value in uniforms.items():
        set_uniform(program, key, value)
    volume.mult_ssbo.bind_to_storage_buffer(0)
    draws, hand_over = 0, _HandOver(frame)
    with Timed(frame, name, samples=True) as timed:
        for (state, depth_free), start, count in _segments(volume.drawlist, method):
            with _drawing(frame, program, depth_free, programs.counter_free, volume.drawlist.light,
                          None if depth_test is None else "1", depth_test, **uniforms) as drawing:  # "1": ALWAYS
                _apply_raster_state(state, drawing, frame)
                draws += _draw_batched(frame, volume.arrays(drawing), drawing, start, count, hand_over)
    return draws, timed


def fill(frame: Frame, volume: GpuVolume, method: str, backend: str, index: int | None = None
         ) -> tuple[PassStats, np.ndarray]:
    """Fill measurement (depth test off) of light ``index``'s volume: fragments rasterised, with and without
    multiplicity, per pixel."""
    fbo = frame.targets.fill
    with gl_pass(frame, fbo, frame.programs.counter, volume.drawlist.light, depth_test=None, blend="add"):
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        draws, timed = _draw_counter(frame, volume, method, "fill", absolute=True, sign=1.0)
    per_pixel = np.frombuffer(frame.targets.fill_tex.read(), np.float32).reshape(fbo.height, fbo.width)
    weighted = int(np.rint(per_pixel.astype(np.float64).sum()))
    result = timed.stats("fill", draws, light=index, in_frame=False, figures={
        "volume_fragments_unweighted": timed.samples, "volume_fragments_weighted": weighted,
        "max_depth_complexity": int(per_pixel.max(initial=0))})
    return result, per_pixel


def stencil_count(frame: Frame, volume: GpuVolume, method: str, offset: int, index: int | None = None
                  ) -> tuple[PassStats, int]:
    """The stencil count pass of light ``index``: (its record, the fragments that passed the depth test)."""
    dl = volume.drawlist
    with gl_pass(frame, frame.targets.color, frame.programs.stencil, dl.light, color=False) as program:
        rawgl.clear_stencil(offset)
        rawgl.stencil_test(True)
        rawgl.stencil_func("always", 0, 0xFF)
        for face, stencil_fail, depth_fail, depth_pass in COUNTING[method].stencil_ops:
            rawgl.stencil_op(face, stencil_fail, depth_fail, depth_pass)
        draws, hand_over = 0, _HandOver(frame)
        with Timed(frame, "count", samples=True) as timed:
            for r in dl.ranges_for(method):
                # "0": NEVER, the depth-fail ops for triangles that fail the test wherever they are drawn
                with _drawing(frame, program, r.depth_free, frame.programs.stencil_free, dl.light, "0",
                              "<") as drawing:
                    _apply_raster_state(COUNTING[method].raster_state(r.role), drawing, frame)
                    rawgl.front_face_clockwise(r.clockwise)
                    draws += _draw_batched(frame, volume.arrays(drawing), drawing, r.start, r.count, hand_over,
                                           r.multiplicity)
    return timed.stats("count", draws, light=index, method=method, backend="stencil"), timed.samples


def read_depth(frame: Frame) -> np.ndarray:
    """(H, W) float32 window depths the depth pass kept, GL row order (row 0 at the bottom)."""
    frame.targets.color.use()
    return rawgl.read_depth(frame.targets.width, frame.targets.height)


def read_coverage(frame: Frame) -> np.ndarray:
    """(H, W) bool: the depth pass drew a scene triangle there, rows top-first."""
    return read_depth(frame)[::-1] < 1.0


def read_stencil_counts(frame: Frame) -> np.ndarray:
    """(H, W) uint8 stencil, rows top-first."""
    frame.targets.color.use()
    return rawgl.read_stencil(frame.targets.width, frame.targets.height)[::-1]


def counter_count(frame: Frame, volume: GpuVolume, method: str, offset: int, index: int | None = None
                  ) -> tuple[PassStats, int]:
    """The counter count pass of light ``index``: (its record, the fragments that passed the depth test)."""
    fbo = frame.targets.count
    counting = COUNTING[method]
    with gl_pass(frame, fbo, frame.programs.counter, volume.drawlist.light, depth_test=counting.counter_depth_test,
                 blend="add"):
        fbo.clear(float(offset), 0.0, 0.0, 0.0)
        draws, timed = _draw_counter(frame, volume, method, "count", absolute=False, sign=counting.counter_sign,
                                     depth_test=counting.counter_depth_test)
    return timed.stats("count", draws, light=index, method=method, backend="counter"), timed.samples


def read_counter_counts(frame: Frame) -> np.ndarray:
    """(H, W) int32 counts from the R32F counter, rows top-first."""
    t = frame.targets
    values = np.frombuffer(t.count_tex.read(), np.float32).reshape(t.height, t.width)[::-1]
    return np.rint(values).astype(np.int32)


def lit(frame: Frame, scene: GpuScene, light, backend: str, light_color=(1.0, 1.0, 1.0), index: int | None = None
        ) -> PassStats:
    """Diffuse and specular of ``light`` (light ``index`` of the bake) where its count is 0: on the
    standard pipeline the scene again, depth test ``==`` against the depth pass; on the snapped one one
    triangle over the screen, shading what the depth pass kept (``shaders.LIT_DEFERRED``)."""
    deferred = frame.programs.lit_deferred
    program = frame.programs.lit if deferred is None else deferred
    with gl_pass(frame, frame.targets.color, program, light, depth_test="==" if deferred is None else None,
                 blend="add", scene=deferred is None):
        set_uniform(program, "u_eye", tuple(float(x) for x in frame.eye))
        set_uniform(program, "u_light_color", tuple(float(x) for x in light_color))
        scene.face_ssbo.bind_to_storage_buffer(1)
        if backend == "stencil":
            set_uniform(program, "u_use_counter", 0)
            rawgl.stencil_test(True)
            rawgl.stencil_func("equal", 0, 0xFF)
            rawgl.stencil_op("front_and_back", "keep", "keep", "keep")
        else:
            set_uniform(program, "u_use_counter", 1)
            frame.targets.count_tex.use(location=0)
            set_uniform(program, "u_counts", 0)
        with Timed(frame, "lit") as timed:
            if deferred is None:
                draws = _draw_scene(frame, scene, program)
            else:
                frame.targets.surface_tex.use(location=1)
                set_uniform(program, "u_surface", 1)
                frame.programs.over_screen.render(moderngl.TRIANGLES, vertices=3)
                draws = 1
    return timed.stats("lit", draws, light=index)


def read_image(frame: Frame):
    """(H, W, 3) uint8 image and (H, W) bool coverage (a scene triangle is visible), rows top-first."""
    t = frame.targets
    rgba = np.frombuffer(t.color_tex.read(), np.uint8).reshape(t.height, t.width, 4)[::-1]
    return np.ascontiguousarray(rgba[:, :, :3]), rgba[:, :, 3] > 0
