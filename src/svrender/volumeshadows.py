"""Stencil shadow volumes from a bake: one technique beside shadow maps and planar shadows.

Per frame: depth + ambient; then per light: pick the counting method (``methods``), optionally measure
fill, count (the 8-bit stencil, or the counter where the stencil could wrap), add that light's diffuse and
specular where its count is 0. Light 0's counts are read back for the mask; the stats record every pass's
draw calls, GPU time (time-elapsed query), wall time and fill. The technique owns what only it needs, kept
across frames: each light's volume on the GPU (restricted to the casters whose volumes can reach a
receiver in view) and the method chosen per view; the ``Renderer`` it is built on owns what every
technique shares.
"""

import time
from collections import OrderedDict
from dataclasses import dataclass
from functools import partial
from typing import ClassVar

import numpy as np

from svgeom.cull import BOX_PAD, object_geometry
from svgeom.errors import BadInput
from svgeom.volumes import LIGHT_CAP, extended_vertices, plane_is_set

from . import occlusion, passes, viewcull
from .camera import Camera, boxes_in_view
from .context import gl_info
from .counting import COUNTING
from .drawlist import build_drawlist
from .methods import METHODS, choose_method
from .renderer import BACKENDS, STENCIL_RANGE, Renderer, RenderResult, light_color, make_mask
from .stats import FillFigures, LightStats, PassStats, RenderStats, record_dict
from .techniques import register
from .viewcull import Boxes, ChunkBounds, chunk_bounds, chunks_beyond, extrusion_slack, triangles_to_draw

#: How many light-cap fan volumes (``VolumeShadows.with_light_cap_fans``, one per set of objects fanned)
#: the technique keeps across frames.
FANNED_KEPT = 8


@register("volumes", "exact stencil shadow volumes from the bake (default)",
          {"method": "auto", "backend": "stencil", "measure": True})
class VolumeShadows:
    def __init__(self, renderer: Renderer, method: str = "auto", backend: str = "stencil", measure: bool = True):
        self.renderer, self.method, self.backend, self.measure = renderer, method, backend, bool(measure)
        bake = renderer.bake
        self.drawlists = [build_drawlist(v, bake.faces) for v in bake.volumes]
        geometry = object_geometry(bake.vertices, bake.faces, bake.object_ids, bake.object_roles,
                                   bake.parameters.get("box_pad", BOX_PAD))  # the boxes the bake culled with
        self.receiver_boxes, self.receivers = geometry.boxes, geometry.receivers
        self.object_boxes = Boxes.of(geometry.boxes[:, 0], geometry.boxes[:, 1], np.zeros(len(geometry.boxes), bool))
        self.casting = [np.bincount(bake.object_ids, weights=v.casting, minlength=len(bake.object_names)) > 0
                        for v in bake.volumes]
        self._volumes = {}
        self._fanned = OrderedDict()  # the last FANNED_KEPT volumes with light caps swapped for fans
        self._chunk_bounds = {}
        self._choices = {}

    @staticmethod
    def _key(index: int, keep_objects: np.ndarray | None):
        """What light ``index``'s volume restricted to ``keep_objects`` is kept under."""
        return index, None if keep_objects is None else keep_objects.tobytes()

    def volume(self, index: int, keep_objects: np.ndarray | None = None):
        """(Volume, GpuVolume) of light ``index``, restricted to the casters in ``keep_objects`` (None: all)."""
        key = self._key(index, keep_objects)
        if key not in self._volumes:
            volume = self.renderer.bake.volumes[index]
            drawlist = self.drawlists[index]
            if keep_objects is not None:
                volume = volume.restricted(keep_objects[self.renderer.bake.vertex_objects])
                drawlist = build_drawlist(volume, self.renderer.bake.faces)
            self._volumes[key] = volume, passes.GpuVolume(self.renderer.ctx, self.renderer.scene, drawlist,
                                                          moved_positions(volume))
        return self._volumes[key]

    def with_light_cap_fans(self, index: int, keep_objects: np.ndarray | None, fanned: np.ndarray, volume):
        """Light ``index``'s GPU ``volume`` (restricted to ``keep_objects``) with the light caps of the
        ``fanned`` objects swapped for their fans (``DrawList.with_light_cap_fans``): made on first use, the
        last ``FANNED_KEPT`` kept for the frames that follow (their chunk bounds with them)."""
        key = (*self._key(index, keep_objects), fanned.tobytes())
        if key in self._fanned:
            self._fanned.move_to_end(key)
        else:
            drawlist = volume.drawlist.with_light_cap_fans(fanned)
            self._fanned[key] = passes.GpuVolume(self.renderer.ctx, self.renderer.scene, drawlist, moved_of=volume)
            while len(self._fanned) > FANNED_KEPT:
                old, gone = self._fanned.popitem(last=False)
                gone.release()
                self._chunk_bounds.pop(old, None)
        return key, self._fanned[key]

    def fanned_objects(self, drawlist, frame, method: str) -> np.ndarray | None:
        """(O,) bool: the objects whose light caps this frame draws as fans (``drawlist.light_cap_fans``),
        or None (none). Where z-fail counts a light cap whatever its depth (``depth_free_chunks``'s
        conditions) and the object's box lies wholly beyond the near plane, its fan counts what its caps do."""
        fans = drawlist.light_cap_fans
        if fans is None or not fans.objects.any() or not caps_fail_wherever_drawn(frame, method, drawlist):
            return None
        beyond = self.object_boxes.beyond(np.asarray(frame.near_slab, np.float64))
        fanned = fans.objects & beyond[:len(fans.objects)]  # (the volume knows objects up to its last vertex's)
        return fanned if fanned.any() else None

    def chunk_bounds(self, index: int, keep_objects: np.ndarray | None, volume, drawlist, key=None) -> ChunkBounds:
        """The view-culling chunks of light ``index``'s draw list restricted to ``keep_objects`` (its
        ``volume`` and ``drawlist``; ``key``: what that draw list is kept under, if not those two), bounded
        once from its extended buffer and kept for the next frame."""
        key = self._key(index, keep_objects) if key is None else key
        if key not in self._chunk_bounds:
            vertices = self.renderer.bake.vertices
            positions = extended_vertices(vertices, volume.light, volume.vertex_clamp, volume.vertex_near)
            self._chunk_bounds[key] = chunk_bounds(positions, drawlist.indices, drawlist.ranges,
                                                   extrusion_slack(vertices, volume.light.homogeneous))
        return self._chunk_bounds[key]

    def snapped_view(self, index: int, keep, source, volume, frame, method: str, pyramid: list):
        """(what the snapped pipeline draws of light ``index``'s GPU ``volume`` — restricted to ``keep``, its
        svgeom Volume ``source`` — in this ``frame`` with ``method``, the count pass's figures of it).

        Its geometry shader runs for every triangle drawn, so it draws only the chunks that may change a
        count: the light caps of objects wholly beyond the near plane swapped for their fans where z-fail
        counts them whatever their depth (``fanned_objects``); the chunks in view (``viewcull``), less those
        wholly behind the depth pass's surfaces where the method counts in front of them (``occluded_chunks``:
        z-pass, z-pass-offset). Where z-fail counts every fragment of a chunk — light caps beyond the near
        plane (``depth_free_chunks``), sides and dark caps wholly behind the surfaces — it is drawn depth-free
        (``DrawRange.depth_free``): no depth computed per fragment, the test before the fragment shader.
        z-pass-offset draws no light cap where all lie beyond the slab it clips them to
        (``wholly_beyond_the_slab``). ``pyramid``: the frame's depths, read back on first use."""
        started = time.perf_counter()
        fanned, bounds_key = self.fanned_objects(volume.drawlist, frame, method), None
        if fanned is not None:
            bounds_key, volume = self.with_light_cap_fans(index, keep, fanned, volume)
        bounds = self.chunk_bounds(index, keep, source, volume.drawlist, bounds_key)
        counting = COUNTING[method]
        hidden = []  # what occluded_chunks finds
        seen = triangles_to_draw(bounds, frame.mvp, frame.w_min, (frame.near_slab, counting.slab_clipped),
                                 partial(occluded_chunks, bounds, frame, method, pyramid, hidden))
        free = depth_free_chunks(bounds, frame, method, volume.drawlist)
        behind = hidden[0] if counting.behind and hidden and hidden[0].any() else None
        if behind is not None:
            free = behind if free is None else free | behind
        caps = bounds.roles == LIGHT_CAP
        if free is not None and seen is None and free[caps].all() and not free[~caps].any():
            volume = volume.with_light_caps_depth_free()  # the common case: no buffer rewritten
        elif free is not None:
            volume = volume.in_view(np.ones(len(volume.drawlist.indices), bool) if seen is None else seen,
                                    np.repeat(free, bounds.sizes))
        elif seen is not None:
            volume = volume.in_view(seen)
        elif wholly_beyond_the_slab(bounds, frame, method):
            volume = volume.without_roles(counting.slab_clipped)
        left_out = occluded_triangles(bounds, hidden) if seen is not None and not counting.behind else 0
        return volume, {"view_cull_ms": (time.perf_counter() - started) * 1e3,
                        "triangles_outside_view": volume.drawlist.stats.get("outside_view", 0),
                        "triangles_occluded": left_out,
                        "triangles_behind_depth_free": 0 if behind is None else occluded_triangles(bounds, hidden),
                        "light_caps_fanned": volume.drawlist.stats.get("light_caps_fanned", 0)}

    def casters_in_view(self, index: int, camera: Camera):
        """Receiver culling: the casters whose volume can reach a receiver box inside the view frustum
        (None when the bake has no reach information, i.e. was baked without culling or clamping)."""
        reach = self.renderer.bake.volumes[index].reach
        if reach is None:
            return None
        visible = boxes_in_view(camera, self.receiver_boxes) & self.receivers
        keep = reach.casters_meeting(visible)
        return None if keep.all() else keep

    def render(self, camera: Camera | None = None, lights=None, clip=None, *, method: str | None = None,
               backend: str | None = None, measure: bool | None = None, wrap_check: bool = True,
               receiver_cull: bool = True, wrap_fallback: bool = True) -> RenderResult:
        """Render one frame. ``lights``: indices into ``bake.volumes`` (default all). ``method``, ``backend``,
        ``measure``: this frame's, in place of the technique's own (None: those). ``measure``: run the fill
        pass (fill figures and the stencil wrap bound). ``wrap_fallback`` (default): a light whose volume layers
        could reach 256 at some visible pixel (the fill bound) is counted with the counter backend instead
        of the 8-bit stencil, and the stats say so: a mask known to be at risk is never produced. With
        ``wrap_fallback=False`` the stencil count is kept and, with ``wrap_check``, light 0 is also counted by
        the counter and the pixels that wrapped reported (for studying the wrap itself).
        ``clip``: a world plane (4,); scene surfaces where it is negative are not drawn (volumes are drawn
        whole) — the mirror's clip plane for a reflected frame (svrender.reflection). ``receiver_cull``: skip
        the volumes of casters that can reach no receiver box in view (bakes with culling or clamping record
        which receivers each caster reaches); no receiver pixel changes."""
        method = self.method if method is None else method
        backend = self.backend if backend is None else backend
        measure = self.measure if measure is None else bool(measure)
        if method not in METHODS:
            raise BadInput(f"method {method!r}: expected one of {', '.join(METHODS)}")
        if backend not in BACKENDS:
            raise BadInput(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
        bake, renderer = self.renderer.bake, self.renderer
        camera, lights, frame = renderer.begin_frame(camera, lights, clip, renderer.volume_programs)
        stats = RenderStats("volumes", (camera.width, camera.height), gl_info(),
                            {"backend": backend, "method_requested": method, "depth": renderer.depth})
        total, drawn = 2 + len(lights) * (3 if measure else 2), [0]

        def advance():  # one more pass drawn
            drawn[0] += 1
            renderer.progress("drawing", drawn[0], total)

        renderer.progress("drawing", 0, total)
        stats.passes.append(passes.depth_ambient(frame, renderer.scene))
        advance()
        counts = None
        pyramid = []  # the depth pass's depths (occlusion.DepthPyramid), read back once, when first needed
        for order, index in enumerate(lights):
            keep = self.casters_in_view(index, camera) if receiver_cull else None
            source, volume = self.volume(index, keep)
            dl = volume.drawlist
            started = time.perf_counter()
            key = (index, method, tuple(camera.eye), camera.near, camera.fov, camera.width, camera.height,
                   None if keep is None else keep.tobytes())
            if key not in self._choices:  # the eye query and the near-ball test depend only on these
                self._choices[key] = choose_method(method, source, dl, bake.vertices, camera)
            choice = self._choices[key]
            chosen = choice["method"]
            offset = int(choice["eye_count"] or 0) if COUNTING[chosen].from_eye else 0
            entry = VolumeLightStats(index, (time.perf_counter() - started) * 1e3,
                                     [float(x) for x in dl.light.homogeneous], dl.light.kind, chosen, choice["why"],
                                     choice["eye_count"], backend, dl.stats,
                                     0 if keep is None else int((~keep & self.casting[index]).sum()))
            view_cull = {}
            if frame.snapped:  # its geometry shader runs for every triangle drawn: only those that may be seen
                volume, view_cull = self.snapped_view(index, keep, source, volume, frame, chosen, pyramid)
            fill_pass, per_pixel = (passes.fill(frame, volume, chosen, backend, index) if measure else (None, None))
            if measure:
                advance()
            if backend == "stencil" and per_pixel is not None and wrap_fallback:
                risk = self._wrap_risk(passes.read_coverage(frame), per_pixel, offset)
                entry.stencil_wrap = risk
                if risk["pixels_at_risk"]:
                    entry.backend = "counter"  # the 8-bit stencil could wrap: count this light exactly instead
                    risk["fallback"] = "counter"
                    stats.warnings.append(
                        f"light {index}: the 8-bit stencil may wrap at {risk['pixels_at_risk']} pixels (up to "
                        f"{risk['max_bound']} volume layers there); counted with the counter backend instead")
            if entry.backend == "stencil":
                count_pass, passed = passes.stencil_count(frame, volume, chosen, offset, index)
            else:
                count_pass, passed = passes.counter_count(frame, volume, chosen, offset, index)
            advance()
            count_pass.figures.update(view_cull)
            count_pass.fill = _fill_figures(fill_pass, passed, entry.backend, chosen)
            if order == 0:
                counts = (passes.read_stencil_counts(frame).astype(np.int32) if entry.backend == "stencil"
                          else passes.read_counter_counts(frame))
            if fill_pass is not None:
                stats.passes.append(fill_pass)
            stats.passes.append(count_pass)
            if backend == "stencil" and per_pixel is not None and not wrap_fallback:
                entry.stencil_wrap = self._wrap_report(frame, index, volume, chosen, offset, per_pixel, counts,
                                                       order == 0 and wrap_check, stats)
            stats.passes.append(passes.lit(frame, renderer.scene, dl.light, entry.backend,
                                           light_color(order, len(lights)), index))
            advance()
            stats.lights.append(entry)
        image, coverage = passes.read_image(frame)
        advance()
        mask = make_mask(counts, coverage)
        counts = np.zeros(coverage.shape, np.int32) if counts is None else counts
        stats.covered, stats.shadowed_light0 = int(coverage.sum()), int((mask == 1).sum())
        return RenderResult(image, mask, counts, coverage, stats)

    @staticmethod
    def _wrap_risk(covered, per_pixel, offset) -> dict:
        """The 8-bit stencil counts modulo 256: a visible pixel (``covered``) can wrap only where the fill
        bound (volume layers drawn there, weighted by multiplicity, plus the eye offset) is ≥ 256."""
        bound = np.where(covered, per_pixel[::-1] + abs(offset), 0)
        return {"max_bound": int(bound.max(initial=0)), "pixels_at_risk": int((bound >= STENCIL_RANGE).sum()),
                "checked": False}

    def _wrap_report(self, frame, index, volume, method, offset, per_pixel, counts, check, stats) -> dict:
        """``_wrap_risk``, and with ``check`` light 0 also counted by the counter and the pixels that wrapped
        to 0 reported."""
        covered = passes.read_coverage(frame)
        report = self._wrap_risk(covered, per_pixel, offset)
        at_risk = report["pixels_at_risk"]
        if at_risk:
            stats.warnings.append(
                f"light {index}: the 8-bit stencil may wrap at {at_risk} pixels "
                f"(up to {report['max_bound']} volume layers there); --backend counter counts exactly")
        if at_risk and check and counts is not None:
            passes.counter_count(frame, volume, method, offset)
            exact = passes.read_counter_counts(frame)
            wrapped = covered & (exact != 0) & (counts == 0)
            report.update(checked=True, wrapped_pixels=int(wrapped.sum()),
                          mismatched_mod256=int((covered & ((exact % STENCIL_RANGE) != counts)).sum()))
            if wrapped.any():
                stats.warnings.append(f"stencil wrapped to 0 at {int(wrapped.sum())} shadowed pixels "
                                         "(counts that are non-zero multiples of 256)")
        return report


    def release(self) -> None:
        """The volumes' GPU buffers."""
        for volume in [*(v for _, v in self._volumes.values()), *self._fanned.values()]:
            volume.release()
        self._volumes.clear()
        self._fanned.clear()


def moved_positions(volume) -> np.ndarray | None:
    """(2N, 4) float32 for the vertex shader's ``in_moved``: the extended buffer's copies that a near or clamp
    plane moves, computed here in float64 (xyz, and w = 2 as the flag), and 0 for the copies the shader
    extrudes itself.
    In float32 on the GPU the ray-plane intersection cancels catastrophically for a far light (its
    coordinates 10⁵ times the scene's), so the planes never reach the shader; None: nothing is moved."""
    if volume.vertex_clamp is None and volume.vertex_near is None:
        return None
    n = len(volume.vertices)
    moved = np.zeros(2 * n, bool)
    if volume.vertex_near is not None:
        moved[:n] = plane_is_set(volume.vertex_near)
    if volume.vertex_clamp is not None:
        moved[n:] = plane_is_set(volume.vertex_clamp)
    positions = np.zeros((2 * n, 4), np.float32)
    positions[moved, :3] = volume.extended_vertices()[moved, :3]
    positions[moved, 3] = 2.0
    return positions


def caps_fail_wherever_drawn(frame, method: str, drawlist) -> bool:
    """The frame counts ``drawlist``'s light caps wherever they are drawn beyond the near plane: z-fail,
    no scene clip (a mirror's reflected frame) and every cap matched to its scene triangle — what the
    depth-free caps (``depth_free_chunks``) and the light-cap fans (``VolumeShadows.fanned_objects``) rest on."""
    return (COUNTING[method].behind and frame.scene_clip is None
            and not drawlist.stats.get("light_caps_unmatched"))


def depth_free_chunks(bounds: ChunkBounds, frame, method: str, drawlist) -> np.ndarray | None:
    """(C,) bool: the chunks of light caps that z-fail counts whatever their depth in this frame, or None (none,
    or not z-fail). Where they are all of them and the view leaves nothing out, the volume is drawn from its own
    buffers with its light-cap ranges depth-free; else its buffers are rewritten for the view, each light-cap
    range split in two (``DrawList.in_view``). A light cap is drawn with its scene triangle's vertices in its
    order, so its depth is that triangle's bit for bit, never below what the depth pass kept: GL_LESS fails
    wherever it is drawn — unless its fragment shader drops it before the near plane, or the frame's scene is
    clipped (a mirror's reflected frame), or it matched no scene triangle. So in a frame without a scene clip,
    of a draw list whose caps all matched, the caps of the chunks wholly beyond the near plane
    (``viewcull.chunks_beyond``) fail it everywhere: drawn depth-free (``DrawRange.depth_free``: the test NEVER
    or ALWAYS, no depth computed, the test before the fragment shader) they count the same. A volume of fewer
    than ``viewcull.MIN_TRIANGLES`` (drawn whole, untested) only where every cap is: rewriting its buffers
    each frame cost what its caps' depth did (the demo's view, z-fail, a scratch A/B: 1.67 -> 1.77x the count
    pass with llvmpipe's own depth, stencil), its own buffers flagged saved it (1.93 -> 1.81x stencil, 1.75 ->
    1.54x counter)."""
    if not caps_fail_wherever_drawn(frame, method, drawlist):
        return None
    free = chunks_beyond(bounds, frame.near_slab, {LIGHT_CAP})
    if bounds.sizes.sum() < viewcull.MIN_TRIANGLES and not free[bounds.roles == LIGHT_CAP].all():
        return None
    return free if free.any() else None


def wholly_beyond_the_slab(bounds: ChunkBounds, frame, method: str) -> bool:
    """Whether ``method`` clips some roles to the slab between the eye and the near plane and every chunk
    of them lies beyond it (``viewcull.chunks_beyond``): those ranges then draw nothing — z-pass-offset's
    light caps seen from afar —, and the volume is drawn without them, from its own buffers. Every volume
    is tested, those drawn whole too (fewer than ``viewcull.MIN_TRIANGLES``): the demo's view, z-pass-offset
    stencil, 3.3 -> 2.7 ms a count pass (a scratch A/B), its caps' geometry shader runs saved."""
    roles = COUNTING[method].slab_clipped
    of_roles = np.isin(bounds.roles, list(roles))
    return bool(of_roles.any()) and bool(chunks_beyond(bounds, frame.near_slab, roles)[of_roles].all())


def occluded_chunks(bounds: ChunkBounds, frame, method: str, pyramid: list, found: list, in_view: np.ndarray
                    ) -> np.ndarray | None:
    """(C,) bool: of the chunks ``in_view``, those wholly behind the surfaces the depth pass kept in this
    frame (``occlusion.chunks_occluded``), appended to ``found``; returned for a method that counts in front
    of them (z-pass, z-pass-offset), which leaves them out, and None (none left out) for z-fail, which
    counts every fragment of theirs and draws them depth-free (``VolumeShadows.snapped_view``). None, and nothing
    found, where ``occlusion.OCCLUSION`` is off. ``pyramid``: the frame's depths, read back on first use."""
    if not occlusion.OCCLUSION:
        return None
    if not pyramid:
        pyramid.append(occlusion.depth_pyramid(passes.read_depth(frame)))
    w_floor = max(frame.w_min, occlusion.W_FRACTION * frame.near)
    found.append(occlusion.chunks_occluded(bounds, frame.mvp, w_floor, pyramid[0], in_view))
    return None if COUNTING[method].behind else found[-1]


def occluded_triangles(bounds: ChunkBounds, found: list) -> int:
    """The triangles of the chunks ``occluded_chunks`` found (0 where it tested none)."""
    return int(sum(bounds.sizes[hidden].sum() for hidden in found))


def _fill_figures(fill_pass: PassStats | None, passed: int, backend: str, method: str) -> FillFigures:
    """A count pass's fill: the fragments it rasterised (from the fill pass, if one ran) and those that
    changed the count, from the ``passed`` depth test samples."""
    if fill_pass is None:
        return FillFigures(None, COUNTING[method].count_updates(passed, None), passed)
    total = fill_pass.figures["volume_fragments_weighted" if backend == "stencil" else "volume_fragments_unweighted"]
    if backend == "counter":
        updates = passed  # the counter's depth test already selects the updating fragments
    else:
        updates = COUNTING[method].count_updates(passed, total)
    return FillFigures(total, updates, passed)


@dataclass
class VolumeLightStats(LightStats):
    """A light drawn with shadow volumes: its homogeneous ``vector`` and ``kind``, the counting ``method``
    chosen and ``why``, the ``eye_count`` (the camera's own count, for the methods that start from it), the
    ``backend`` it was counted with, its draw list's figures, the casters whose volumes receiver culling left
    out, and the stencil wrap check (``_wrap_risk``; None without a fill pass). ``cpu_ms``: the method
    choice."""

    vector: list
    kind: str
    method: str
    why: str
    eye_count: int | None
    backend: str
    drawlist: dict
    casters_skipped: int
    stencil_wrap: dict | None = None
    cpu_key: ClassVar[str] = "choose_ms"

    @property
    def shows(self) -> str:
        return self.method

    def summary(self, settings: dict) -> str:
        return f"light {self.light}: {self.method} — {self.why}"

    def to_dict(self) -> dict:
        out = record_dict(self, {"cpu_ms": self.cpu_key}, skip=("casters_skipped",))
        out["receiver_culling"] = {"casters_skipped": self.casters_skipped}
        return out
