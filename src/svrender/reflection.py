"""Planar reflections (the seed's last technique) for any of the renderer's techniques.

The seed's recipe, with its "reflect the camera" variant: (1) the mirror polygon into the stencil, (2) the
scene as seen from the reflected camera, masked by the stencil, with a clip plane at the mirror so that
nothing behind it shows, (3) the semi-transparent mirror surface, (4) the scene. Here:

* **Reflected camera.** Reflecting eye, target and up in the mirror plane gives a look-at camera ``C'``;
  for a reflection ``R``, ``R a × R b = −R (a × b)``, so ``C'``'s right axis is ``−R s`` and rendering the
  reflected world ``R·x`` from the real camera equals rendering the world from ``C'`` with the image's
  columns reversed (pixel centres are symmetric: column ``i`` ↔ ``W − 1 − i``). Drawing through ``C'``
  needs no flipped winding in the rasteriser — the column flip at composition *is* the winding flip — and
  the lights need no reflecting: seen from ``C'`` the real world is lit by the real lights, which is the
  reflected world lit by the reflected lights. Shadows in the reflection are therefore the technique's own
  shadows of the real scene (exact for volumes), seen from ``C'``.
* **Clip plane.** The reflected frame is rendered with ``clip`` = the mirror plane oriented toward the real
  eye and moved ``MIRROR_CLIP_OFFSET`` behind the mirror's own surface: scene surfaces on the far side of
  the mirror (which would stand between ``C'`` and the mirror) and the mirror itself are not drawn; shadow
  volumes are drawn whole (see ``passes.apply_scene_clip``).
* **Order.** The stencil counts of shadow volumes need the whole stencil buffer while a frame is drawn, so
  the reflected frame is drawn first, on the same targets, and kept in a texture (the image every
  technique reads back anyway, uploaded once; a render-to-texture would save the round trip); then the
  real frame; then (1) the visible mirror triangles (depth ``==`` against the real frame) set stencil 1,
  and (2)+(3) one full-screen pass, stencil ``== 1``, writes ``(1 − opacity)·reflection + opacity·surface``
  (blend ``SRC_ALPHA, ONE_MINUS_SRC_ALPHA``), where the surface is the real frame's lit mirror surface.
  The mask, counts and coverage are the real frame's.
"""

from dataclasses import replace

import moderngl
import numpy as np

from svgeom.errors import BadInput

from . import passes, rawgl
from .camera import Camera, scene_bounds
from .context import parking_framebuffer
from .planar import coplanar_faces, normalize_plane
from .renderer import RenderResult
from .stats import MirrorStats, PassStats

#: The clip plane sits this fraction of the scene's bounding radius behind the mirror surface.
MIRROR_CLIP_OFFSET = 1e-4
DEFAULT_OPACITY = 0.25

_QUAD_VERTEX = """
#version 430
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

_QUAD_FRAGMENT = """
#version 430
uniform sampler2D u_reflection;
uniform float u_opacity;
out vec4 color;
void main() {
    ivec2 size = textureSize(u_reflection, 0);
    ivec2 p = ivec2(gl_FragCoord.xy);
    color = vec4(texelFetch(u_reflection, ivec2(size.x - 1 - p.x, p.y), 0).rgb, 1.0 - u_opacity);
}
"""


def reflection_matrix(plane: np.ndarray) -> np.ndarray:
    """The 4×4 reflection in the plane ``n·x + d = 0`` (unit n): ``x − 2 (n·x + d) n``."""
    n, d = plane[:3], plane[3]
    m = np.eye(4)
    m[:3, :3] -= 2 * np.outer(n, n)
    m[:3, 3] = -2 * d * n
    return m


def reflected_camera(camera: Camera, plane: np.ndarray) -> Camera:
    """``C'``: eye and target reflected as points, up as a direction; same lens, size and near plane."""
    m = reflection_matrix(plane)
    eye = m[:3, :3] @ camera.eye + m[:3, 3]
    target = m[:3, :3] @ camera.target + m[:3, 3]
    return Camera(eye, target, m[:3, :3] @ camera.up, camera.fov, camera.width, camera.height, camera.near)


def oriented_mirror(camera: Camera, plane) -> np.ndarray:
    plane = normalize_plane(plane, "mirror")
    side = float(plane[:3] @ camera.eye + plane[3])
    if abs(side) <= 1e-12:
        raise BadInput("mirror: the eye lies on the mirror plane")
    return plane if side > 0 else -plane


class Mirror:
    """The mirror's triangles (scene triangles on the plane) and the GL objects that composite it."""

    def __init__(self, renderer, plane):
        bake = renderer.bake
        self.renderer, self.ctx = renderer, renderer.ctx
        self.plane = normalize_plane(plane, "mirror")
        faces = np.asarray(bake.faces, np.int64)
        on = coplanar_faces(bake.vertices, faces, self.plane)
        if not on.any():
            raise BadInput(f"mirror {np.round(self.plane, 6).tolist()}: no scene triangle lies on the plane "
                           "(the mirror polygon must be part of the scene)")
        self.triangles = int(on.sum())
        _, self.radius = scene_bounds(np.asarray(bake.vertices, np.float64))
        ctx = self.ctx
        self.ibo = ctx.buffer(np.ascontiguousarray(faces[on], np.uint32).tobytes())
        self.arrays = passes.VertexArrays(ctx, [(renderer.scene.vbo, "4f", "in_vert")], self.ibo)
        self.quad_program = ctx.program(vertex_shader=_QUAD_VERTEX, fragment_shader=_QUAD_FRAGMENT)
        self.quad_vbo = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], np.float32).tobytes())
        self.quad = ctx.vertex_array(self.quad_program, [(self.quad_vbo, "2f", "in_pos")])
        self.texture = None

    def release(self):
        parking_framebuffer(self.ctx).use()
        self.arrays.release()
        for obj in (self.quad, self.quad_vbo, self.quad_program, self.ibo, self.texture):
            if obj is not None:
                obj.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def clip_plane(self, camera: Camera) -> np.ndarray:
        plane = oriented_mirror(camera, self.plane)
        return plane - np.array([0.0, 0.0, 0.0, MIRROR_CLIP_OFFSET * max(self.radius, 1e-12)])

    def keep_reflection(self, image: np.ndarray) -> None:
        """Upload the reflected frame (rows top-first, as every technique reads it back) as a texture."""
        height, width = image.shape[:2]
        if self.texture is None or self.texture.size != (width, height):
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((width, height), 3)
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.texture.write(np.ascontiguousarray(image[::-1], np.uint8).tobytes())

    def composite(self, frame: passes.Frame, opacity: float) -> tuple[PassStats, np.ndarray]:
        """Stencil 1 on the visible mirror pixels; there, blend the (column-flipped) reflection under the
        real frame's mirror surface. Two passes: the stencil they share outlives the first's state."""
        fbo = frame.targets.color
        program = frame.programs.stencil  # the pipeline that drew the frame's depth, for the "==" test
        with passes.Timed(frame, "mirror") as timed:
            with passes.gl_pass(frame, fbo, program, (0.0, 0.0, 0.0, 1.0), color=False, depth_test="=="):
                rawgl.clear_stencil(0)
                rawgl.stencil_test(True)
                rawgl.stencil_func("always", 0, 0xFF)
                rawgl.stencil_op("front_and_back", "keep", "keep", "incr_wrap")
                self.arrays(program).render(moderngl.TRIANGLES)
            with passes.gl_pass(frame, fbo, self.quad_program, (0.0, 0.0, 0.0, 1.0), depth_test=None,
                                blend="over"):
                rawgl.stencil_test(True)
                rawgl.stencil_func("equal", 1, 0xFF)
                rawgl.stencil_op("front_and_back", "keep", "keep", "keep")
                self.texture.use(location=0)
                passes.set_uniform(self.quad_program, "u_reflection", 0)
                passes.set_uniform(self.quad_program, "u_opacity", float(opacity))
                self.quad.render(moderngl.TRIANGLE_STRIP)
        mirror_pixels = passes.read_stencil_counts(frame) == 1
        return timed.stats("mirror", 2), mirror_pixels


def render_mirrored(renderer, draw, camera: Camera, plane, opacity: float = DEFAULT_OPACITY) -> RenderResult:
    """A frame with a planar mirror. ``draw(camera, clip) -> RenderResult`` renders one frame of any
    technique on ``renderer``'s targets (leaving its colour and depth there). ``opacity``: how much of the
    mirror's own lit surface shows over the reflection (0: a perfect mirror)."""
    if not (np.isfinite(opacity) and 0 <= opacity <= 1):
        raise BadInput(f"mirror opacity {opacity}: expected a number in [0, 1]")
    with Mirror(renderer, plane) as mirror:
        reflected = reflected_camera(camera, oriented_mirror(camera, mirror.plane))
        clip = mirror.clip_plane(camera)
        reflection = draw(reflected, clip)
        mirror.keep_reflection(reflection.image)
        result = draw(camera, None)
        targets = renderer.targets(camera.width, camera.height)
        frame = passes.Frame(renderer.ctx, targets, renderer.last_programs, camera.mvp(), camera.eye,
                             camera.near_slab(), camera.near, renderer.queries)
        mirror_pass, mirror_pixels = mirror.composite(frame, opacity)
        image, _ = passes.read_image(frame)
    mirrored = MirrorStats(mirror.plane.tolist(), mirror.triangles, float(opacity), int(mirror_pixels.sum()),
                           reflected.eye.tolist(), clip.tolist(), reflection.stats)
    stats = replace(result.stats, mirror=mirrored,
                    passes=[replace(p, reflection=True) for p in reflection.stats.passes] + result.stats.passes
                    + [mirror_pass])
    out = RenderResult(image, result.mask, result.counts, result.coverage, stats)
    out.mirror_pixels = mirror_pixels
    out.reflection = reflection
    return out
