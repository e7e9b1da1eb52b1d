"""Planar shadows (the seed's study question: "project the objects' triangles onto the plane and draw them
with dark colour"), with the stencil buffer doing the two things projection alone gets wrong.

The receiver is the set of scene triangles lying on the plane ``A x + B y + C z + D = 0`` (within
``PLANE_TOLERANCE`` of the scene's size) — the receiver polygon. The casters are the other triangles.
For a light ``L`` (point or directional, homogeneous) and the plane ``P`` oriented so that ``P·L > 0``,
the 4×4 matrix ``M = (P·L) I − L Pᵀ`` sends every point to where the light's ray through it meets the plane;
the caster triangles are drawn with ``u_mvp = camera · M`` through the shared vertex shader, clipped by
``gl_ClipDistance = P·x`` (computed before projection, and linear in homogeneous coordinates, so the part of
a caster below the plane — which casts nothing on it — is cut off exactly).

Per light, on the frame's depth and stencil (after the one depth + ambient pass):

1. the receiver triangles, depth test ``==`` (the same primitives as the depth pass, so exact), stencil
   ``+1``: only pixels where the receiver is *visible* become 1 — nothing is drawn outside the receiver;
2. the projected casters, depth test off, stencil test ``== 1`` with ``+1`` on pass: the first projection
   to reach a pixel makes it 2 and every later one fails, so overlapping projections darken once;
3. the receiver again, depth ``==``, stencil ``−1``: shadowed receiver pixels end at 1, all others at 0;
4. the ordinary lit pass (``passes.lit``, stencil ``== 0``): diffuse and specular everywhere except the
   projected shadow, which keeps its ambient ("dark") colour.

A caster vertex at or above the light's height over the plane would project to the wrong side (an
anti-shadow), so such triangles are left out and counted in ``stats.lights[i].casters_above_light``.
Only the plane receives shadows: ``mask`` is 1 on visible receiver pixels in light 0's projected shadow,
0 on every other visible pixel, 255 on background.
"""

import time
from dataclasses import dataclass
from typing import ClassVar

import moderngl
import numpy as np

from svgeom.errors import BadInput
from svgeom.lights import parse_numbers

from . import passes, rawgl
from .camera import Camera, scene_bounds
from .context import gl_info, parking_framebuffer
from .renderer import Renderer, RenderResult, light_color, make_mask
from .stats import LightStats, PassStats, RenderStats
from .techniques import REQUIRED, register

#: A vertex is on the plane when its distance is below this fraction of the scene's bounding radius.
PLANE_TOLERANCE = 1e-5


def parse_plane(text, name: str = "plane") -> np.ndarray:
    """``A,B,C,D`` → (4,) float64 with a unit normal (BadInput on anything else)."""
    return normalize_plane(parse_numbers(text, 4, f"--{name}", "A,B,C,D (the plane Ax+By+Cz+D=0)"), name)


def normalize_plane(plane, name: str = "plane") -> np.ndarray:
    plane = np.asarray(plane, np.float64).reshape(4)
    length = float(np.linalg.norm(plane[:3]))
    if not length > 0:
        raise BadInput(f"{name} {plane.tolist()}: the normal (A,B,C) is zero")
    return plane / length


def coplanar_faces(vertices: np.ndarray, faces: np.ndarray, plane) -> np.ndarray:
    """(F,) bool: scene triangles whose three vertices lie on ``plane`` (unit normal) within tolerance."""
    vertices = np.asarray(vertices, np.float64)
    _, radius = scene_bounds(vertices)
    distance = np.abs(vertices @ plane[:3] + plane[3])
    on = distance <= PLANE_TOLERANCE * max(radius, 1e-12)
    return on[np.asarray(faces, np.int64)].all(axis=1)


def projection_matrix(plane: np.ndarray, light: np.ndarray) -> np.ndarray:
    """``M = (P·L) I − L Pᵀ``: a point x goes to the plane point on the light's ray through x."""
    return float(plane @ light) * np.eye(4) - np.outer(light, plane)


@register("planar", "planar shadows: the casters projected onto one receiver plane", {"plane": REQUIRED})
class PlanarShadows:
    """Planar-shadow frames of one bake on a ``Renderer``'s context, GPU scene and render targets."""

    def __init__(self, renderer, plane):
        bake = renderer.bake
        self.renderer, self.ctx = renderer, renderer.ctx
        self.plane = normalize_plane(plane)
        faces = np.asarray(bake.faces, np.int64)
        vertices = np.asarray(bake.vertices, np.float64)
        self.receivers = coplanar_faces(vertices, faces, self.plane)
        if not self.receivers.any():
            raise BadInput(f"plane {np.round(self.plane, 6).tolist()}: no scene triangle lies on it "
                           "(the receiver polygon must be part of the scene)")
        self.faces, self.vertices = faces, vertices
        program = renderer.programs.stencil
        scene = renderer.scene
        self.receiver_ibo = self.ctx.buffer(np.ascontiguousarray(faces[self.receivers], np.uint32).tobytes())
        self.receiver_vao = self.ctx.vertex_array(program, [(scene.vbo, "4f", "in_vert")], self.receiver_ibo)
        self._casters = {}

    def release(self):
        parking_framebuffer(self.ctx).use()
        for ibo, vao, _ in self._casters.values():
            if vao is not None:
                vao.release()
                ibo.release()
        self._casters.clear()
        self.receiver_vao.release()
        self.receiver_ibo.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def oriented_plane(self, light: np.ndarray) -> np.ndarray:
        side = float(self.plane @ light)
        if side == 0:
            raise BadInput("planar shadows: the light lies on the receiver plane (or is parallel to it)")
        return self.plane if side > 0 else -self.plane

    def casters(self, index: int):
        """(ibo, vao, info) of light ``index``'s caster triangles: off the plane, below the light."""
        if index not in self._casters:
            light = self.renderer.bake.volumes[index].light.homogeneous
            plane = self.oriented_plane(light)
            height = self.vertices @ plane[:3] + plane[3]  # > 0 on the light's side
            candidate = ~self.receivers
            if light[3] != 0:
                level = float(plane @ light) / light[3]  # the light's height over the plane
                above = (height >= level)[self.faces].any(axis=1) & candidate
            else:
                above = np.zeros(len(self.faces), bool)
            keep = candidate & ~above & (height > 0)[self.faces].any(axis=1)
            info = {"casters": int(keep.sum()), "casters_above_light": int(above.sum()),
                    "receivers": int(self.receivers.sum())}
            if keep.any():
                ibo = self.ctx.buffer(np.ascontiguousarray(self.faces[keep], np.uint32).tobytes())
                vao = self.ctx.vertex_array(self.renderer.programs.stencil,
                                            [(self.renderer.scene.vbo, "4f", "in_vert")], ibo)
            else:
                ibo = vao = None
            self._casters[index] = (ibo, vao, info)
        return self._casters[index]

    def _count_receivers(self, frame, op: str) -> None:
        """One pass over the receivers as the depth pass drew them (depth ``==``, its clip): the stencil
        ``op`` ("incr_wrap", "decr_wrap") where they are visible."""
        with passes.gl_pass(frame, frame.targets.color, self.renderer.programs.stencil, (0.0, 0.0, 0.0, 1.0),
                            color=False, depth_test="==", scene=True):
            rawgl.stencil_test(True)
            rawgl.stencil_func("always", 0, 0xFF)
            rawgl.stencil_op("front_and_back", "keep", "keep", op)
            self.receiver_vao.render(moderngl.TRIANGLES)

    def shadow_stencil(self, frame, index: int) -> PassStats:
        """Steps 1–3 of the module docstring: stencil 1 exactly on the visible receiver pixels in shadow.
        Three passes, each with its own state (``passes.gl_pass``); the stencil they share outlives them."""
        light = self.renderer.bake.volumes[index].light.homogeneous
        plane = self.oriented_plane(light)
        _, vao, info = self.casters(index)
        with passes.Timed(frame, f"planar{index}") as timed:
            frame.targets.color.use()
            rawgl.clear_stencil(0)
            self._count_receivers(frame, "incr_wrap")
            draws = 1
            if vao is not None:
                with passes.gl_pass(frame, frame.targets.color, self.renderer.programs.stencil,
                                    (0.0, 0.0, 0.0, 1.0), color=False, depth_test=None) as program:
                    rawgl.stencil_test(True)
                    rawgl.stencil_func("equal", 1, 0xFF)
                    rawgl.stencil_op("front_and_back", "keep", "keep", "incr_wrap")
                    passes.set_uniform(program, "u_mvp", frame.mvp @ projection_matrix(plane, light))
                    passes.set_uniform(program, "u_clip", tuple(float(x) for x in plane))
                    rawgl.near_slab_clip(True)  # keep only the casters' parts above the plane
                    vao.render(moderngl.TRIANGLES)
                self._count_receivers(frame, "decr_wrap")
                draws += 2
        return timed.stats("planar-stencil", draws, light=index, figures=dict(info))

    def render(self, camera: Camera | None = None, lights=None, clip=None) -> RenderResult:
        """One frame: depth + ambient, then per light the planar shadow stencil and the lit pass."""
        renderer, bake = self.renderer, self.renderer.bake
        camera, lights, frame = renderer.begin_frame(camera, lights, clip)
        stats = RenderStats("planar", (camera.width, camera.height), gl_info(), {"plane": self.plane.tolist()})
        stats.passes.append(passes.depth_ambient(frame, renderer.scene))
        counts = None
        for order, index in enumerate(lights):
            started = time.perf_counter()
            _, _, info = self.casters(index)
            prepare_ms = (time.perf_counter() - started) * 1e3
            stats.passes.append(self.shadow_stencil(frame, index))
            if order == 0:
                counts = passes.read_stencil_counts(frame).astype(np.int32)
            stats.passes.append(passes.lit(frame, renderer.scene, bake.volumes[index].light, "stencil",
                                           light_color(order, len(lights)), index))
            stats.lights.append(PlanarLightStats(index, prepare_ms, **info))
            if info["casters_above_light"]:
                stats.warnings.append(f"light {index}: {info['casters_above_light']} caster triangles reach "
                                      "the light's height over the plane and were left out")
        image, coverage = passes.read_image(frame)
        mask = make_mask(counts, coverage)
        stats.covered, stats.shadowed_light0 = int(coverage.sum()), int((mask == 1).sum())
        return RenderResult(image, mask, counts, coverage, stats)


@dataclass
class PlanarLightStats(LightStats):
    """A light drawn as a planar shadow: the caster triangles projected onto the plane, those left out
    because they reach the light's height over it, and the receiver triangles; ``cpu_ms``: selecting the
    casters."""

    casters: int
    casters_above_light: int
    receivers: int
    cpu_key: ClassVar[str] = "prepare_ms"

    @property
    def shows(self) -> str:
        return "planar"

    def summary(self, settings: dict) -> str:
        return (f"light {self.light}: planar shadow, {self.casters} caster triangles onto {self.receivers} "
                "receiver triangles")


def render_planar(bake, camera: Camera | None = None, plane=(0.0, 1.0, 0.0, 0.0), lights=None,
                  clip=None) -> RenderResult:
    """One planar-shadow frame of ``bake`` (see ``PlanarShadows``); GPU resources are released afterwards."""
    with Renderer(bake) as renderer, PlanarShadows(renderer, plane) as planar:
        return planar.render(camera, lights, clip)
