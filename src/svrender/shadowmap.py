"""Shadow maps (Williams 1978), the technique the seed weighs against shadow volumes, on the same renderer.

Per light: render the scene's depth from the light into a depth texture, then, drawing the scene from the
camera, move each visible point toward the light by a bias, project it into the map and compare depths
(hardware comparison sampling: a ``sampler2DShadow`` with ``compare_func '<='`` answers "lit" per tap);
PCF averages N×N taps one texel apart. Why each choice:

* **Projection.** Directional light (w = 0): orthographic, fitted to the scene's extent across the light
  direction (every texel lands on the scene). Spot light: one perspective frustum over its cone (up to
  ``SPOT_FRUSTUM_HALF_ANGLE``; wider cones as point lights). Point light: one perspective frustum when every
  scene vertex is within ``SINGLE_FRUSTUM_HALF_ANGLE`` of the mean direction (one map, all texels useful); otherwise the
  scene surrounds the light and a cube map is used — six 90° perspective faces, each N×N, laid out 3×2 in
  one depth texture (an atlas instead of a cube texture so that every face is sampled with the same 2D
  PCF code; taps are clamped to their face's tile). The face of a point is its major axis from the light,
  which is exactly the 90° frustum it lies in. Perspective faces reuse ``svrender.camera.Camera`` (far
  plane at infinity, near plane at half the exact distance from the light to the nearest triangle, so no
  caster is clipped).
* **Bias, in texels.** Depth is stored at texel centres, so a surface sampled one texel away is compared
  with its own depth there: off by up to (k + ½)·texel·tanθ for a tap k texels away on a surface at angle θ
  to the light. The receiver is moved toward the light (along the light ray, so the map coordinate does
  not change: a pure depth bias) by ``texel · (bias + slope_bias · (r + 1) · tanθ)`` world units, where
  ``texel`` is one texel's world size at that point and ``r`` the PCF radius. Bias in texel units is
  resolution-independent; too little gives acne (self-shadowing stripes), too much detaches shadows from
  their casters (light leaks at contacts) — the compare command measures both.
* **Mask.** Light 0's PCF shadow fraction (shadowed taps / N²) is drawn into the R32F target with the same
  depth test ``==`` as the lit pass; ``mask`` is 1 where it is > 0.5. ``counts`` holds the number of
  shadowed taps (0..N²). A surface facing away from the light is fully shadowed (it is dark anyway).
"""

import time
from dataclasses import dataclass
from typing import ClassVar

import moderngl
import numpy as np

from svgeom.errors import BadInput
from svgeom.lights import Light, as_vector

from . import passes, rawgl, shaders
from .camera import Camera, scene_bounds
from .context import gl_info, parking_framebuffer
from .methods import point_triangle_distance
from .renderer import Renderer, RenderResult, light_color, make_mask
from .stats import LightStats, PassStats, RenderStats
from .techniques import register

#: A point light gets one perspective map when the scene fits in a cone of this half-angle, else a cube map.
SINGLE_FRUSTUM_HALF_ANGLE = 45.0
#: A spot light gets one perspective map over its cone when the cone's half-angle is at most this.
SPOT_FRUSTUM_HALF_ANGLE = 75.0
PCF_SIZES = (1, 3, 5)
DEFAULT_SIZE, DEFAULT_BIAS, DEFAULT_SLOPE_BIAS, DEFAULT_PCF = 1024, 1.0, 1.0, 3
MAX_VIEWS = 6

LIT_SHADOWMAP = """
#version 430
in vec3 v_world;
uniform vec4 u_light;
uniform vec3 u_eye;
uniform vec3 u_light_color;
uniform int u_write_fraction;   // 1: write the shadow fraction (mask pass), 0: add diffuse + specular
uniform sampler2DShadow u_map;
uniform vec2 u_atlas;           // atlas size in texels
uniform int u_views;            // 1: one map; 6: cube faces +x -x +y -y +z -z
uniform mat4 u_view_mvp[6];
uniform vec4 u_tile[6];         // texel rectangle of each view in the atlas: x0, y0, w, h
uniform vec4 u_axis[6];         // xyz: view forward (perspective), w: 0 perspective / >0 ortho texel size
uniform float u_texel_tan[6];   // perspective: 2 tan(fov/2) / N (texel size per unit of view depth)
uniform float u_bias;
uniform float u_slope_bias;
uniform int u_radius;           // PCF radius: the kernel is (2r + 1)^2 taps
out vec4 color;
""" + shaders._SURFACE + shaders.SPOT + """
int view_of(vec3 d) {
    if (u_views == 1) return 0;
    vec3 a = abs(d);
    if (a.x >= a.y && a.x >= a.z) return d.x >= 0.0 ? 0 : 1;
    if (a.y >= a.z) return d.y >= 0.0 ? 2 : 3;
    return d.z >= 0.0 ? 4 : 5;
}
void main() {
    vec3 n = visible_normal(u_eye, v_world);
    vec3 l = normalize(u_light.xyz - v_world * u_light.w);
    float cosine = dot(n, l);
    float shadow = 1.0;
    if (cosine > 0.0) {
        int k = view_of(v_world - u_light.xyz);
        float texel = u_axis[k].w > 0.0 ? u_axis[k].w
                                        : u_texel_tan[k] * dot(u_axis[k].xyz, v_world - u_light.xyz);
        float tangent = min(sqrt(max(1.0 - cosine * cosine, 0.0)) / max(cosine, 1e-3), 50.0);
        vec3 biased = v_world + l * texel * (u_bias + u_slope_bias * float(u_radius + 1) * tangent);
        vec4 clip = u_view_mvp[k] * vec4(biased, 1.0);
        vec3 ndc = clip.xyz / clip.w;
        vec4 tile = u_tile[k];
        vec2 texel_coord = tile.xy + (ndc.xy * 0.5 + 0.5) * tile.zw;   // in atlas texels
        float ref = ndc.z * 0.5 + 0.5;
        float lit = 0.0;
        for (int dy = -u_radius; dy <= u_radius; ++dy)
            for (int dx = -u_radius; dx <= u_radius; ++dx) {
                vec2 t = clamp(texel_coord + vec2(dx, dy), tile.xy + 0.5, tile.xy + tile.zw - 0.5);
                lit += texture(u_map, vec3(t / u_atlas, ref));
            }
        float taps = float((2 * u_radius + 1) * (2 * u_radius + 1));
        shadow = 1.0 - lit / taps;
    }
    if (u_write_fraction != 0) { color = vec4(shadow, 0.0, 0.0, 0.0); return; }
    vec3 v = normalize(u_eye - v_world);
    float diffuse = max(cosine, 0.0);
    float specular = diffuse > 0.0 ? pow(max(dot(n, normalize(l + v)), 0.0), 48.0) : 0.0;
    color = vec4((1.0 - shadow) * spot_factor(v_world) * u_light_color * (albedo() * diffuse + 0.3 * specular), 0.0);
}
"""


def check_settings(size: int, bias: float, slope_bias: float, pcf: int) -> None:
    if int(size) != size or not 16 <= size <= 8192:
        raise BadInput(f"shadow map size {size}: expected an integer in 16..8192")
    if int(pcf) not in PCF_SIZES:
        raise BadInput(f"PCF kernel {pcf}: expected one of {', '.join(map(str, PCF_SIZES))} (an N×N kernel)")
    for name, value in (("bias", bias), ("slope bias", slope_bias)):
        if not (np.isfinite(value) and value >= 0):
            raise BadInput(f"shadow map {name} {value}: expected a finite number >= 0")


def _ortho_view(vertices: np.ndarray, light: np.ndarray, size: int) -> dict:
    """A directional light's orthographic view, fitted to the scene's extent across and along the light."""
    toward = light[:3] / np.linalg.norm(light[:3])
    forward = -toward
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    coords = vertices @ np.stack([right, up, forward]).T
    lo, hi = coords.min(axis=0), coords.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    lo, hi = lo - 0.01 * span, hi + 0.01 * span
    extent = float(max(hi[0] - lo[0], hi[1] - lo[1]))  # square texels: one scale across the map
    centre = (lo + hi) / 2
    lo[:2], hi[:2] = centre[:2] - extent / 2, centre[:2] + extent / 2
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, up, forward  # z grows away from the light
    proj = np.eye(4)  # x, y: the square of side `extent` around the centre; z: [lo, hi] -> [-1, 1]
    proj[0, 0] = proj[1, 1] = 2 / extent
    proj[0, 3], proj[1, 3] = -2 * centre[0] / extent, -2 * centre[1] / extent
    proj[2, 2], proj[2, 3] = 2 / (hi[2] - lo[2]), -2 * lo[2] / (hi[2] - lo[2]) - 1
    return {"mvp": proj @ view, "axis": forward, "ortho_texel": extent / size, "texel_tan": 0.0}


def plan_views(vertices: np.ndarray, faces: np.ndarray, light, size: int) -> dict:
    """The light's shadow-map views: ``kind`` ('ortho', 'perspective' or 'cube') and per view its matrix,
    forward axis and texel-size terms; the atlas holds the views side by side (3×2 for a cube). A spot
    whose cone is at most ``SPOT_FRUSTUM_HALF_ANGLE`` wide gets one perspective view along its axis
    covering its cone (it lights nothing outside); a wider one is mapped as its point light."""
    spot = light if isinstance(light, Light) and light.is_spot else None
    light = as_vector(light)
    vertices = np.asarray(vertices, np.float64)
    if light[3] == 0:
        views = [_ortho_view(vertices, light, size)]
        return {"kind": "ortho", "views": views, "atlas": (size, size), "tiles": [(0, 0)]}
    position = light[:3] / light[3]
    d = vertices - position
    distance = np.linalg.norm(d, axis=1)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    nearest = float(point_triangle_distance(position, a, b, c).min(initial=np.inf))
    if not nearest > 0:
        raise BadInput("shadow map: the point light lies on a scene triangle")
    near = 0.5 * nearest
    unit = d / np.maximum(distance, 1e-300)[:, None]
    mean = unit.mean(axis=0)
    cone = np.degrees(np.arccos(np.clip(unit @ (mean / max(np.linalg.norm(mean), 1e-300)), -1, 1))).max()
    over_cone = spot is not None and np.degrees(spot.outer_cone) <= SPOT_FRUSTUM_HALF_ANGLE
    if over_cone:
        mean, cone = spot.spot_axis, float(np.degrees(spot.outer_cone))
    if over_cone or (np.linalg.norm(mean) > 1e-9 and cone <= SINGLE_FRUSTUM_HALF_ANGLE):
        axis = mean / np.linalg.norm(mean)
        half = min(cone * 1.02 + 0.5, 89.0)
        up = np.array([0.0, 1.0, 0.0]) if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        camera = Camera(position, position + axis, up, 2 * half, size, size, near=near)
        views = [{"mvp": camera.mvp(), "axis": axis, "ortho_texel": 0.0,
                  "texel_tan": 2 * np.tan(np.radians(half)) / size}]
        return {"kind": "perspective", "views": views, "atlas": (size, size), "tiles": [(0, 0)]}
    axes = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    ups = [(0, 1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (0, 1, 0)]
    views = []
    for axis, up in zip(axes, ups):
        camera = Camera(position, position + np.array(axis, float), up, 90.0, size, size, near=near)
        views.append({"mvp": camera.mvp(), "axis": np.array(axis, float), "ortho_texel": 0.0,
                      "texel_tan": 2.0 / size})
    return {"kind": "cube", "views": views, "atlas": (3 * size, 2 * size),
            "tiles": [(size * (k % 3), size * (k // 3)) for k in range(6)]}


@register("shadowmap", "shadow maps: depth from the light, PCF (cube maps for point lights)",
          {"size": DEFAULT_SIZE, "bias": DEFAULT_BIAS, "slope_bias": DEFAULT_SLOPE_BIAS, "pcf": DEFAULT_PCF})
class ShadowMapper:
    """Shadow-map frames of one bake, on a ``Renderer``'s GPU scene, context and render targets."""

    def __init__(self, renderer, size: int = DEFAULT_SIZE, bias: float = DEFAULT_BIAS,
                 slope_bias: float = DEFAULT_SLOPE_BIAS, pcf: int = DEFAULT_PCF):
        check_settings(size, bias, slope_bias, pcf)
        self.renderer, self.size, self.bias, self.slope_bias, self.pcf = renderer, int(size), float(bias), \
            float(slope_bias), int(pcf)
        ctx = renderer.ctx
        limit = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=shaders.VERTEX, fragment_shader=LIT_SHADOWMAP)
        scene = renderer.scene
        self.depth_vao = ctx.vertex_array(renderer.programs.stencil, [(scene.vbo, "4f", "in_vert")], scene.ibo)
        self.lit_vao = ctx.vertex_array(self.program, [(scene.vbo, "4f", "in_vert")], scene.ibo)
        self.plans = {}
        self.maps = {}
        self.limit = limit

    def release(self):
        parking_framebuffer(self.ctx).use()  # never leave a released framebuffer current
        for texture, fbo in self.maps.values():
            fbo.release()
            texture.release()
        self.maps.clear()
        for obj in (self.depth_vao, self.lit_vao, self.program):
            obj.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def plan(self, index: int) -> dict:
        if index not in self.plans:
            bake = self.renderer.bake
            plan = plan_views(bake.vertices, np.asarray(bake.faces, np.int64), bake.volumes[index].light,
                              self.size)
            if max(plan["atlas"]) > self.limit:
                raise BadInput(f"shadow map {self.size}: a {plan['kind']} map needs a {plan['atlas'][0]}x"
                               f"{plan['atlas'][1]} depth texture, over this GL's limit {self.limit}")
            self.plans[index] = plan
        return self.plans[index]

    def _map(self, index: int):
        if index not in self.maps:
            plan = self.plan(index)
            texture = self.ctx.depth_texture(plan["atlas"])
            texture.filter = (moderngl.NEAREST, moderngl.NEAREST)  # each PCF tap one exact comparison
            texture.compare_func = "<="  # hardware comparison: sampler2DShadow returns 1 where lit
            texture.repeat_x = texture.repeat_y = False
            self.maps[index] = (texture, self.ctx.framebuffer(depth_attachment=texture))
        return self.maps[index]

    def depth_from_light(self, frame: passes.Frame, index: int) -> dict:
        """Render the light's depth into its map (every view, one draw each), both faces, depth test <."""
        plan = self.plan(index)
        texture, fbo = self._map(index)
        with passes.gl_pass(frame, fbo, self.renderer.programs.stencil, (0.0, 0.0, 0.0, 1.0),
                            depth_write=True) as program:
            fbo.viewport = (0, 0, *plan["atlas"])
            fbo.clear(depth=1.0)
            rawgl.depth_clamp(plan["kind"] == "ortho")  # casters beyond the fitted slab still occlude
            with passes.Timed(frame, f"shadowmap{index}") as timed:
                for view, (x, y) in zip(plan["views"], plan["tiles"]):
                    fbo.viewport = (x, y, self.size, self.size)
                    passes.set_uniform(program, "u_mvp", view["mvp"])
                    self.depth_vao.render(moderngl.TRIANGLES)
        return timed.stats("shadowmap", len(plan["views"]), light=index,
                           figures={"kind": plan["kind"], "map": list(plan["atlas"])})

    def _shade(self, frame: passes.Frame, index: int, light_color, write_fraction: bool) -> PassStats:
        plan = self.plan(index)
        texture, _ = self._map(index)
        fbo = frame.targets.count if write_fraction else frame.targets.color
        light = self.renderer.bake.volumes[index].light
        with passes.gl_pass(frame, fbo, self.program, light, depth_test="==", blend=None if write_fraction else "add",
                            scene=True) as program:
            if write_fraction:
                fbo.clear(0.0, 0.0, 0.0, 0.0)
            self._set_lit_uniforms(frame, program, plan, texture, light_color, write_fraction)
            with passes.Timed(frame, "shadowmap-fraction" if write_fraction else "shadowmap-lit") as timed:
                self.lit_vao.render(moderngl.TRIANGLES)
        return timed.stats("fraction" if write_fraction else "lit", 1, light=index, in_frame=not write_fraction)

    def _set_lit_uniforms(self, frame, program, plan, texture, light_color, write_fraction: bool) -> None:
        """The lit program's uniforms: the eye, the light's colour, the views of its map and the filter."""
        passes.set_uniform(program, "u_eye", tuple(float(x) for x in frame.eye))
        passes.set_uniform(program, "u_light_color", tuple(float(x) for x in light_color))
        passes.set_uniform(program, "u_write_fraction", int(write_fraction))
        passes.set_uniform(program, "u_atlas", tuple(float(x) for x in plan["atlas"]))
        passes.set_uniform(program, "u_views", len(plan["views"]))
        views = plan["views"] + [plan["views"][0]] * (MAX_VIEWS - len(plan["views"]))
        tiles = plan["tiles"] + [plan["tiles"][0]] * (MAX_VIEWS - len(plan["tiles"]))
        program["u_view_mvp"].write(np.concatenate(
            [np.ascontiguousarray(v["mvp"].T, np.float32).reshape(-1) for v in views]).tobytes())
        program["u_tile"].write(np.array([(x, y, self.size, self.size) for x, y in tiles], np.float32).tobytes())
        program["u_axis"].write(np.array([(*v["axis"], v["ortho_texel"]) for v in views], np.float32).tobytes())
        program["u_texel_tan"].write(np.array([v["texel_tan"] for v in views], np.float32).tobytes())
        passes.set_uniform(program, "u_bias", self.bias)
        passes.set_uniform(program, "u_slope_bias", self.slope_bias)
        passes.set_uniform(program, "u_radius", (self.pcf - 1) // 2)
        texture.use(location=0)
        passes.set_uniform(program, "u_map", 0)
        self.renderer.scene.face_ssbo.bind_to_storage_buffer(1)

    def render(self, camera: Camera | None = None, lights=None, clip=None) -> RenderResult:
        """One frame: depth + ambient; per light its map and its shadow-mapped diffuse + specular; then
        light 0's shadow fraction for the mask (not counted in ``stats.frame``)."""
        renderer = self.renderer
        camera, lights, frame = renderer.begin_frame(camera, lights, clip)
        targets = frame.targets
        stats = RenderStats("shadowmap", (camera.width, camera.height), gl_info(),
                            {"shadowmap": {"size": self.size, "bias": self.bias, "slope_bias": self.slope_bias,
                                           "pcf": self.pcf}})
        stats.passes.append(passes.depth_ambient(frame, renderer.scene))
        for order, index in enumerate(lights):
            started = time.perf_counter()
            self.plan(index)
            plan_ms = (time.perf_counter() - started) * 1e3
            stats.passes.append(self.depth_from_light(frame, index))
            stats.passes.append(self._shade(frame, index, light_color(order, len(lights)), False))
            stats.lights.append(ShadowMapLightStats(index, plan_ms, self.plans[index]["kind"]))
        targets.color.use()
        image, coverage = passes.read_image(frame)
        stats.passes.append(self._shade(frame, lights[0], (1.0, 1.0, 1.0), True))
        fraction = np.frombuffer(targets.count_tex.read(), np.float32).reshape(targets.height, targets.width)[::-1]
        taps = self.pcf * self.pcf
        counts = np.rint(fraction * taps).astype(np.int32)
        mask = make_mask((fraction > 0.5).astype(np.int32), coverage)
        stats.covered, stats.shadowed_light0 = int(coverage.sum()), int((mask == 1).sum())
        return RenderResult(image, mask, counts, coverage, stats)


@dataclass
class ShadowMapLightStats(LightStats):
    """A light drawn with a shadow map: its ``kind`` of map (perspective, cube or orthographic views);
    ``cpu_ms``: planning its views. The map's size and filter are the frame's settings."""

    kind: str
    cpu_key: ClassVar[str] = "plan_ms"

    @property
    def shows(self) -> str:
        return self.kind

    def summary(self, settings: dict) -> str:
        m = settings["shadowmap"]
        return (f"light {self.light}: {self.kind} shadow map {m['size']}², PCF {m['pcf']}×{m['pcf']}, bias "
                f"{m['bias']}, slope bias {m['slope_bias']}")


def render_shadowmap(bake, camera: Camera | None = None, size: int = DEFAULT_SIZE, bias: float = DEFAULT_BIAS,
                     slope_bias: float = DEFAULT_SLOPE_BIAS, pcf: int = DEFAULT_PCF, lights=None,
                     clip=None) -> RenderResult:
    """One shadow-mapped frame of ``bake`` (see ``ShadowMapper``); GPU resources are released afterwards."""
    with Renderer(bake) as renderer, ShadowMapper(renderer, size, bias, slope_bias, pcf) as mapper:
        return mapper.render(camera, lights, clip)


__all__ = ["ShadowMapper", "render_shadowmap", "plan_views", "PCF_SIZES", "scene_bounds"]
