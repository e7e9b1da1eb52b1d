"""Would a compute shader make the snapped count pass cheaper on llvmpipe? A measured answer.

llvmpipe runs vertex and geometry shaders on one thread and compute shaders on all of them, so the idea is
to move the snapped pipeline's per-triangle work (``shaders.SNAPPED_GEOMETRY``: transform, watertight
clip, snap to the 1/256 px grid, the depth plane's float64 slopes) into a compute pre-pass that writes
the snapped triangles to a storage buffer, and to draw those with a vertex shader that only fetches them
(an indirect draw: the pre-pass counts what it emits). The pre-pass here is the shipped geometry shader's
own code, its ``EmitVertex`` calls turned into buffer writes (a strip's odd triangles wound (v1, v0, v2),
as GL winds them), so both paths draw the same triangles; the benchmark checks that their stencil counts
agree bit for bit before it reports a time.

Drawn: ``bench/compare.py``'s zdm2 view (480×270), every triangle of its volume (sides and caps, no view
culling), as a z-fail stencil count against the scene's depth (rasterised, the same for every path). Each
path's count is glFinish-bracketed; the paths take turns frame by frame; medians of ``FRAMES`` frames:

* rasterised: llvmpipe's own depth (a pass-through vertex shader, no fragment work);
* geometry shader: the shipped snapped pipeline (``SNAPPED_VERTEX`` + ``SNAPPED_GEOMETRY`` + the snapped
  fragment shader, which writes ``gl_FragDepth``);
* compute pre-pass + draw, and its pre-pass alone.

    .venv/bin/python bench/computecost.py

Prints a table and writes ``bench/results/computecost.json``.
"""

import json
import platform
import time
from pathlib import Path

import moderngl
import numpy as np

import depth
from svrender import passes, rawgl, shaders
from svrender.context import get_context, gl_info

ROOT = Path(__file__).resolve().parent.parent
FRAMES = 12

PASS_THROUGH = "#version 430\nuniform mat4 u_mvp;\nin vec4 in_vert;\nvoid main() { gl_Position = u_mvp * in_vert; }\n"
WORLD_OUT = "#version 430\nin vec4 in_vert;\nout vec4 v_position;\nvoid main() { v_position = in_vert; }\n"
NO_COLOUR = "#version 430\nout vec4 colour;\nvoid main() { colour = vec4(1.0); }\n"
SNAPPED_FRAGMENT = ("#version 430\n" + shaders._SNAPPED_FRAGMENT
                    + "out vec4 colour;\nvoid main() { snapped_depth(); colour = vec4(1.0); }\n")

#: What the pre-pass writes per snapped triangle: its three window corners and the depth plane (anchor and
#: float-pair slopes) the geometry shader hands the fragment shader as flat outputs.
TRIANGLE = "struct Snapped { vec4 corners01; vec4 corner2; vec4 anchor; vec4 slope; };\n"

EMIT_TO_BUFFER = """
void emit(int count) {
    vec3 strip[MAX_CORNERS];
    for (int i = 0, low = 1, high = count - 1; i < count; i++) {
        int k = i == 0 ? 0 : (i % 2 == 1 ? low++ : high--);
        strip[i] = window_corner(corners[PLANES % 2][k]);
    }
    uint first = atomicAdd(vertex_count, uint(3 * (count - 2))) / 3u;
    for (int i = 2; i < count; i++) {
        uint slot = first + uint(i - 2);
        if (slot >= u_capacity) return;
        dvec3 a = dvec3(strip[i - 2]), b = dvec3(strip[i - 1]), c = dvec3(strip[i]);
        precise double area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
        precise double dx = ((b.z - a.z) * (c.y - a.y) - (c.z - a.z) * (b.y - a.y)) / area;
        precise double dy = ((b.x - a.x) * (c.z - a.z) - (c.x - a.x) * (b.z - a.z)) / area;
        dvec2 slope = area != 0.0 ? dvec2(dx, dy) : dvec2(0.0);
        vec2 high = vec2(slope);
        bool odd = (i - 2) % 2 == 1;
        vec3 p = odd ? strip[i - 1] : strip[i - 2], q = odd ? strip[i - 2] : strip[i - 1];
        snapped[slot].corners01 = vec4(p.xy, q.xy);
        snapped[slot].corner2 = vec4(strip[i].xy, 0.0, 0.0);
        snapped[slot].anchor = vec4(strip[i - 2], 0.0);
        snapped[slot].slope = vec4(high, vec2(slope - dvec2(high)));
    }
}
"""

DRAW_SNAPPED = "#version 430\n" + TRIANGLE + """
layout(std430, binding = 2) readonly buffer Out { Snapped snapped[]; };
uniform vec2 u_viewport;
flat out vec3 g_anchor;
flat out vec4 g_slope;
void main() {
    Snapped t = snapped[gl_VertexID / 3];
    int k = gl_VertexID % 3;
    vec2 corner = k == 0 ? t.corners01.xy : (k == 1 ? t.corners01.zw : t.corner2.xy);
    g_anchor = t.anchor.xyz;
    g_slope = t.slope;
    gl_Position = vec4(corner / u_viewport * 2.0 - 1.0, 0.0, 1.0);
}
"""


def compute_source() -> str:
    """The shipped geometry shader as a compute shader over the volume's triangles, one invocation each."""
    gs = shaders.SNAPPED_GEOMETRY
    body, emit_at = gs.index("const int MAX_CORNERS"), gs.index("void emit(int count) {")
    main_at = gs.index("void main() {")
    main = gs[main_at:].replace("void main() {", """void main() {
    uint t = gl_GlobalInvocationID.x;
    if (t >= u_triangles) return;
    vec4 v_position[3] = vec4[3](corner[index[3u * t]], corner[index[3u * t + 1u]], corner[index[3u * t + 2u]]);""")
    assert main != gs[main_at:]
    return ("#version 430\nlayout(local_size_x = 64) in;\n" + TRIANGLE + """
layout(std430, binding = 0) readonly buffer Corners { vec4 corner[]; };
layout(std430, binding = 1) readonly buffer Indices { uint index[]; };
layout(std430, binding = 2) writeonly buffer Out { Snapped snapped[]; };
layout(std430, binding = 3) buffer Command { uint vertex_count; uint instances; uint first_vertex; uint base; };
uniform uint u_triangles;
uniform uint u_capacity;
uniform mat4 u_mvp;
uniform vec4 u_clip;
uniform vec2 u_viewport;
uniform vec4 u_window;
uniform float u_w_min;
""" + gs[body:emit_at] + EMIT_TO_BUFFER + main)


def set_uniforms(program, values: dict) -> None:
    for name, value in values.items():
        if name not in program:
            continue
        if isinstance(value, np.ndarray):
            program[name].write(np.ascontiguousarray(value.T, np.float32).tobytes())  # column-major
        else:
            program[name].value = value


def main():
    bake, cameras = depth.compare_view("zdm2", (480, 270))
    camera = cameras[0]
    width, height = camera.width, camera.height
    volume = bake.volumes[0].with_caps()
    indices = np.ascontiguousarray(volume.per_triangle()[0], np.uint32)
    corners = np.ascontiguousarray(volume.extended_vertices(), np.float32)
    triangles, capacity = len(indices), 2 * len(indices)  # a clipped triangle emits up to 7; few are clipped

    ctx = get_context()
    target = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 4)])
    depth_stencil = rawgl.create_depth_stencil(width, height)
    rawgl.attach_depth_stencil(target.glo, depth_stencil)
    viewport = (0, 0, width, height)  # this bench draws in a viewport the size of the view
    uniforms = {"u_mvp": camera.mvp(), "u_clip": (0.0, 0.0, 0.0, 1.0), "u_viewport": (float(width), float(height)),
                "u_raster": tuple(float(v) for v in viewport),
                "u_window": tuple(float(v) for v in passes.raster_window(width, height, viewport)),
                "u_w_min": 1e-6 * camera.near, "u_depth_clamp": 1, "u_triangles": triangles, "u_capacity": capacity}
    rasterised = ctx.program(vertex_shader=PASS_THROUGH, fragment_shader=NO_COLOUR)
    geometry = ctx.program(vertex_shader=WORLD_OUT, geometry_shader=shaders.SNAPPED_GEOMETRY,
                           fragment_shader=SNAPPED_FRAGMENT)
    drawing = ctx.program(vertex_shader=DRAW_SNAPPED, fragment_shader=SNAPPED_FRAGMENT)
    snapping = ctx.compute_shader(compute_source())
    for program in (rasterised, geometry, drawing, snapping):
        set_uniforms(program, uniforms)

    scene_corners = np.concatenate([bake.vertices, np.ones((len(bake.vertices), 1))], axis=1)
    scene = ctx.vertex_array(rasterised, [(ctx.buffer(scene_corners.astype(np.float32).tobytes()), "4f", "in_vert")],
                             ctx.buffer(np.ascontiguousarray(bake.faces, np.uint32).tobytes()))
    corner_buffer, index_buffer = ctx.buffer(corners.tobytes()), ctx.buffer(indices.tobytes())
    volume_arrays = {name: ctx.vertex_array(program, [(corner_buffer, "4f", "in_vert")], index_buffer)
                     for name, program in (("rasterised", rasterised), ("geometry shader", geometry))}
    snapped_buffer = ctx.buffer(reserve=capacity * 64)
    command = ctx.buffer(reserve=16)
    snapped_arrays = ctx.vertex_array(drawing, [])

    def pre_pass():
        command.write(np.array([0, 1, 0, 0], np.uint32).tobytes())
        for binding, buffer in enumerate((corner_buffer, index_buffer, snapped_buffer, command)):
            buffer.bind_to_storage_buffer(binding)
        snapping.run((triangles + 63) // 64)
        ctx.memory_barrier()

    def count(path: str):
        """(ms, stencil): the scene's depth, then ``path``'s z-fail count (only the count is timed)."""
        target.use()
        ctx.viewport = (0, 0, width, height)
        target.color_mask, target.depth_mask = (True,) * 4, True
        target.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        rawgl.clear_stencil(0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        scene.render(moderngl.TRIANGLES)
        target.color_mask, target.depth_mask = (False,) * 4, False
        rawgl.stencil_test(True)
        rawgl.stencil_func("always")
        rawgl.stencil_op("back", "keep", "incr_wrap", "keep")
        rawgl.stencil_op("front", "keep", "decr_wrap", "keep")
        rawgl.depth_clamp(True)
        ctx.finish()
        started = time.perf_counter()
        if path in volume_arrays:
            volume_arrays[path].render(moderngl.TRIANGLES)
        else:
            pre_pass()
            if path == "compute pre-pass + draw":
                snapped_arrays.render_indirect(command, moderngl.TRIANGLES, count=1)
        ctx.finish()
        elapsed = (time.perf_counter() - started) * 1e3
        stencil = rawgl.read_stencil(width, height)
        rawgl.stencil_test(False)
        rawgl.depth_clamp(False)
        return elapsed, stencil

    paths = ("rasterised", "geometry shader", "compute pre-pass + draw", "compute pre-pass alone")
    stencils = {path: count(path)[1] for path in paths}  # (warm: programs, buffers)
    emitted = int(np.frombuffer(command.read(), np.uint32)[0]) // 3
    if emitted > capacity:
        raise SystemExit(f"the pre-pass emitted {emitted} triangles, more than its buffer's {capacity}")
    if not stencils["geometry shader"].any():
        raise SystemExit("the geometry shader's count is 0 everywhere: the view shows no shadow to compare")
    if not np.array_equal(stencils["geometry shader"], stencils["compute pre-pass + draw"]):
        raise SystemExit("the compute pre-pass counts differently from the geometry shader: nothing to compare")
    times = {path: [] for path in paths}
    for _ in range(FRAMES):
        for path in paths:
            times[path].append(count(path)[0])
    print(f"zdm2 view (bench/compare.py), {width}x{height}, z-fail stencil count of all {triangles} volume "
          f"triangles ({emitted} snapped ones drawn); median of {FRAMES} frames; {gl_info()['GL_RENDERER']}")
    rows = depth.relative_rows(times, "rasterised")
    out = ROOT / "bench/results/computecost.json"
    out.write_text(json.dumps({"machine": platform.machine(), "gl": gl_info(), "view": f"zdm2 {width}x{height}",
                               "volume_triangles": triangles, "snapped_triangles_drawn": emitted,
                               "stencils_agree": True, "rows": rows}, indent=1))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
