"""Where the snapped count pass spends its time on llvmpipe: the same z-fail stencil count pass of
``bench/compare.py``'s zdm2 view (480×270) with llvmpipe's own depth, with the snapped pipeline, and with
pieces of the snapped pipeline taken out — the geometry shader's clipping, the fragment shader's float64
depth (float32 instead), its depth write, and finally everything but a pass-through geometry shader (with
and without the fragment shader's depth write).

The variants draw wrong images (they exist to time the pieces, never to render): each is the snapped
program with its GLSL source edited here, built fresh. Medians of 5 frames per variant, the variants taking
turns over 3 rounds. Run: ``.venv/bin/python bench/snapcost.py``; prints a table and writes
``bench/results/snapcost.json``.
"""

import json
import platform
from pathlib import Path

import depth
from svrender import renderer, shaders

ROOT = Path(__file__).resolve().parent.parent


FAST_UNCLIPPED = """
void emit_unclipped(vec4 p, vec4 q, vec4 r) {   // emit(3) of corners p, q, r, without the arrays
    vec3 sa = window_corner(p), sb = window_corner(q), sc = window_corner(r);
    dvec3 a = dvec3(sa), b = dvec3(sb), c = dvec3(sc);
    precise double area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
    precise double dx = ((b.z - a.z) * (c.y - a.y) - (c.z - a.z) * (b.y - a.y)) / area;
    precise double dy = ((b.x - a.x) * (c.z - a.z) - (c.x - a.x) * (b.z - a.z)) / area;
    g_anchor = sa;
    dvec2 slope = area != 0.0 ? dvec2(dx, dy) : dvec2(0.0);
    vec2 high = vec2(slope);
    g_slope = vec4(high, vec2(slope - dvec2(high)));
    gl_Position = vec4((sa.xy - u_raster.xy) / u_raster.zw * 2.0 - 1.0, 0.0, 1.0);
    gl_PrimitiveID = gl_PrimitiveIDIn; EmitVertex();
    gl_Position = vec4((sb.xy - u_raster.xy) / u_raster.zw * 2.0 - 1.0, 0.0, 1.0);
    gl_PrimitiveID = gl_PrimitiveIDIn; EmitVertex();
    gl_Position = vec4((sc.xy - u_raster.xy) / u_raster.zw * 2.0 - 1.0, 0.0, 1.0);
    gl_PrimitiveID = gl_PrimitiveIDIn; EmitVertex();
    EndPrimitive();
}
"""


def variants() -> dict:
    """name: (depth mode, geometry shader source, snapped fragment header source)."""
    gs, fs = shaders.SNAPPED_GEOMETRY, shaders._SNAPPED_FRAGMENT  # edited copies below, for timing only
    clip_start, clip_end = gs.index("    if (clipped) {"), gs.index("    emit(count);")
    unclipped = "    for (int i = 0; i < 3; i++) corners[PLANES % 2][i] = corners[0][i];\n"
    no_clip = gs[:clip_start] + unclipped + gs[clip_end:]
    float_depth = fs.replace("dvec2 slope = dvec2(g_slope.xy) + dvec2(g_slope.zw);", "vec2 slope = g_slope.xy;")
    float_depth = float_depth.replace(
        "precise double exact = double(g_anchor.z) + slope.x * double(offset.x) + slope.y * double(offset.y);",
        "precise float exact = g_anchor.z + slope.x * offset.x + slope.y * offset.y;")
    no_write = fs.replace("    gl_FragDepth = fragment_depth;\n", "")
    pass_through = gs[:gs.index("void main() {")] + """void main() {
    for (int i = 0; i < 3; i++) {
        g_anchor = vec3(0.0); g_slope = vec4(0.0);
        gl_Position = u_mvp * v_position[i];
        gl_PrimitiveID = gl_PrimitiveIDIn;
        EmitVertex();
    }
    EndPrimitive();
}
"""
    copied = "    } else {\n        for (int i = 0; i < 3; i++) corners[PLANES % 2][i] = corners[0][i];\n    }\n"
    fast = gs.replace("void main() {", FAST_UNCLIPPED + "\nvoid main() {").replace(
        copied + "    emit(count);",
        "        emit(count);\n    } else {\n"
        "        emit_unclipped(corners[0][0], corners[0][1], corners[0][2]);\n    }")
    assert no_clip != gs and float_depth != fs and no_write != fs and fast.count("emit_unclipped") == 2
    return {"rasterised (llvmpipe's own depth)": ("rasterised", gs, fs),
            "snapped": ("snapped", gs, fs),
            "snapped, geometry shader without clipping": ("snapped", no_clip, fs),
            "snapped, unclipped triangles emitted without arrays": ("snapped", fast, fs),
            "snapped, float32 depth in the fragment shader": ("snapped", gs, float_depth),
            "snapped, no gl_FragDepth write": ("snapped", gs, no_write),
            "pass-through geometry shader, depth written": ("snapped", pass_through, fs),
            "pass-through geometry shader, no depth write": ("snapped", pass_through, no_write)}


def main():
    bake, cameras = depth.compare_view("zdm2", (480, 270))
    original = shaders.SNAPPED_GEOMETRY, shaders._SNAPPED_FRAGMENT
    table = variants()  # from the original sources, before any is swapped in
    times = {name: [] for name in table}
    try:
        for _ in range(3):
            for name, (mode, geometry, fragment) in table.items():
                shaders.SNAPPED_GEOMETRY, shaders._SNAPPED_FRAGMENT = geometry, fragment
                renderer._PROGRAMS.clear()  # build this variant's programs afresh
                with renderer.Renderer(bake, mode) as view:
                    view.render(cameras[0], "zfail", "stencil", measure=False)  # warm
                    times[name] += [depth.count_pass_ms(view.render(cameras[0], "zfail", "stencil", measure=False))
                                    for _ in range(5)]
    finally:
        shaders.SNAPPED_GEOMETRY, shaders._SNAPPED_FRAGMENT = original
        renderer._PROGRAMS.clear()
    print("zdm2 view (bench/compare.py), 480x270, z-fail, stencil: the count pass, median of 15 frames")
    rows = depth.relative_rows(times, "rasterised (llvmpipe's own depth)")
    out = ROOT / "bench/results/snapcost.json"
    out.write_text(json.dumps({"machine": platform.machine(), "view": "zdm2 480x270", "rows": rows}, indent=1))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
