"""GLSL sources, in two pipelines: the standard one (``VERTEX`` + a fragment shader) and the snapped one
(``SNAPPED_VERTEX`` + ``SNAPPED_GEOMETRY`` + the same fragment shader with ``fragment(..., True)``), used
by the shadow-volume passes on rasterisers that snap coverage but not depth (see below).

Within a pipeline one vertex stage serves every program that draws the scene or a volume (the snapped
pipeline's deferred lit pass draws one triangle over the screen, ``DEFERRED_VERTEX``). Why: the depth pass,
the standard pipeline's lit pass and the light caps of the z-fail count must produce bit-identical depths
for the same triangle; ``invariant gl_Position`` guarantees that only when the same expression computes it from the
same inputs. The shader also does the Doom 3 BFG extrusion: a vertex with
w = 0 in the bake's extended buffer goes to the point at infinity ``(v.xyz * L.w - L.xyz, 0)`` — for the
scene's own vertices (w = 1) it is the identity, so the scene and the volumes share one vertex buffer. A
clamped caster's far vertices (and near-clamped ones' near vertices) are moved to their planes instead:
``in_moved``, a per-light attribute of positions computed in float64 on the CPU.

Per-triangle data (multiplicities, face normals, object ids) live in shader storage buffers indexed by
``gl_PrimitiveID``, which counts triangles from the start of each draw (``u_first`` adds the offset).
"""

_POSITION = """
uniform vec4 u_light;
in vec4 in_vert;           // xyz, and w = 1 (finite) or 0 (extrude to infinity away from the light)
in vec4 in_moved;          // w = 2: xyz is where a near or clamp plane moves this copy (computed in float64 on
                           // the CPU, where the ray-plane intersection does not cancel); otherwise not moved
                           // (an unbound attribute reads (0, 0, 0, 1), so the flag cannot be w = 1)
vec4 extended_position() {
    vec3 d = in_vert.xyz * u_light.w - u_light.xyz;
    if (in_moved.w > 1.5) {    // clamped volume: the point where the extrusion ray meets the plane
        return vec4(in_moved.xyz, 1.0);
    } else if (in_vert.w > 0.5) {
        return vec4(in_vert.xyz, 1.0);
    }
    return vec4(d, 0.0);
}
"""

VERTEX = """
#version 430
uniform mat4 u_mvp;
uniform vec4 u_clip;       // world-space plane, used only while GL_CLIP_DISTANCE0 is enabled
out vec3 v_world;
out float gl_ClipDistance[1];
invariant gl_Position;
""" + _POSITION + """
void main() {
    vec4 p = extended_position();
    v_world = in_vert.xyz;
    gl_ClipDistance[0] = dot(u_clip, p);
    gl_Position = u_mvp * p;
}
"""

_SURFACE = """
layout(std430, binding = 1) readonly buffer Faces { vec4 face[]; };   // xyz: unit normal, w: object id
uniform int u_first;       // first triangle of this draw in the scene's index buffer
const vec3 PALETTE[6] = vec3[6](vec3(0.80, 0.78, 0.74), vec3(0.85, 0.55, 0.35), vec3(0.45, 0.62, 0.85),
                                vec3(0.55, 0.78, 0.50), vec3(0.82, 0.70, 0.40), vec3(0.70, 0.55, 0.80));
vec3 albedo_of(int f) { return PALETTE[int(face[f].w) % 6]; }
vec3 visible_normal_of(int f, vec3 eye, vec3 world) {   // the side of flat triangle f that the eye sees
    vec3 n = face[f].xyz;
    return dot(n, eye - world) < 0.0 ? -n : n;
}
vec3 albedo() { return albedo_of(u_first + gl_PrimitiveID); }
vec3 visible_normal(vec3 eye, vec3 world) { return visible_normal_of(u_first + gl_PrimitiveID, eye, world); }
"""

AMBIENT = """
#version 430
uniform vec3 u_ambient;
layout(location = 0) out vec4 color;
layout(location = 1) out vec4 surface;   // where the target has it (``Targets.scene``): see LIT_DEFERRED
""" + _SURFACE + """
void main() {
    FRAGMENT_DEPTH();
    color = vec4(albedo() * u_ambient, 1.0);
    int f = u_first + gl_PrimitiveID;
    surface = vec4(float(f & 0xFFFF), float(f >> 16), SURFACE_DEPTH, 1.0);   // exact: 16-bit halves
}
"""

#: A spot light's cone (svgeom.lights.Light.cone_uniforms): KHR_lights_punctual's angular attenuation,
#: clamp(cos · scale + offset)², with cos the cosine between the spot's axis and the direction from the light.
#: Lights without a cone pass scale 0 and get 1. Needs ``u_light`` declared before it.
SPOT = """
uniform vec3 u_spot_axis;
uniform vec2 u_spot_cone;  // (scale, offset)
float spot_factor(vec3 world) {
    if (u_spot_cone.x == 0.0) return 1.0;
    float t = clamp(dot(u_spot_axis, normalize(world - u_light.xyz)) * u_spot_cone.x + u_spot_cone.y, 0.0, 1.0);
    return t * t;
}
"""

_LIGHTING = """
uniform vec4 u_light;
uniform vec3 u_eye;
uniform vec3 u_light_color;
uniform int u_use_counter;
uniform sampler2D u_counts;
""" + _SURFACE + SPOT + """
bool counted_in_shadow() { return u_use_counter != 0 && abs(texelFetch(u_counts, ivec2(gl_FragCoord.xy), 0).r) > 0.5; }
vec3 lit_color(int f, vec3 world) {   // diffuse + specular of the light on triangle f at world
    vec3 n = visible_normal_of(f, u_eye, world);
    vec3 l = normalize(u_light.xyz - world * u_light.w);
    vec3 v = normalize(u_eye - world);
    float diffuse = max(dot(n, l), 0.0);
    float specular = diffuse > 0.0 ? pow(max(dot(n, normalize(l + v)), 0.0), 48.0) : 0.0;
    return spot_factor(world) * u_light_color * (albedo_of(f) * diffuse + 0.3 * specular);
}
"""

LIT = """
#version 430
out vec4 color;
""" + _LIGHTING + """
void main() {
    FRAGMENT_DEPTH();
    if (counted_in_shadow()) discard;
    color = vec4(lit_color(u_first + gl_PrimitiveID, WORLD), 0.0);
}
"""

STENCIL_COUNT = """
#version 430
void main() { FRAGMENT_DEPTH(); }
"""

COUNTER = """
#version 430
#ifdef SNAPPED_PIPELINE
flat in float g_multiplicity;  // read once a triangle by the geometry shader (SNAPPED_GEOMETRY_COUNTER)
#define TRIANGLE_MULTIPLICITY g_multiplicity
#else
layout(std430, binding = 0) readonly buffer Multiplicity { int multiplicity[]; };
uniform int u_first;       // first triangle of this draw in the light's index buffer
#define TRIANGLE_MULTIPLICITY float(multiplicity[u_first + gl_PrimitiveID])
#endif
uniform float u_sign;      // +1: front faces add (z-pass); -1: back faces add (z-fail)
uniform int u_absolute;    // 1: add |m| whatever the facing (the fill / wrap-bound measurement)
out float value;
void main() {
    FRAGMENT_DEPTH();
    float m = TRIANGLE_MULTIPLICITY;
    value = u_absolute != 0 ? abs(m) : (gl_FrontFacing ? m : -m) * u_sign;
}
"""


# -- Snapped depth: a count whose depth agrees with its coverage on llvmpipe ------------------------------
#
# llvmpipe decides coverage from vertices snapped to 1/256 px but interpolates depth from a float32 plane
# through the *unsnapped* positions (Mesa's FIXME in lp_state_setup.c). On a shadow volume's side seen
# almost edge-on — a sliver 1e-5 px wide and hundreds long — a pixel centre just outside the true sliver
# falls inside the snapped one and gets an extrapolated depth on the wrong side of the receiver, while
# its partner triangle gets the right one: the ±m no longer cancel (../shared/research/sparkles-llvmpipe.md).
#
# The snapped pipeline makes depth a function of the very triangle that decides coverage. Its geometry
# shader transforms each triangle, clips it — watertight: an edge shared by two triangles is
# cut at the same point from both — to the GL viewport shrunk by a quarter pixel (so no pixel centre is lost
# and the rasteriser never clips; that viewport is wider than the view, ``passes.raster_viewport``, so that
# few triangles need clipping), to w >= a tiny positive bound and to the world plane ``u_clip``, snaps
# every corner to the rasteriser's 1/256 px grid and emits it at w = 1 with z = 0 (never clipped). The
# fragment shader then writes the depth of the *snapped* triangle at the pixel centre: its plane's slopes
# come from exact edge functions of the snapped corners (small dyadic numbers, whose products float64
# holds exactly) and are evaluated in float64 — the value of the plane that decided coverage, not an
# extrapolation from another one. Near-plane clipping
# becomes a per-pixel test on that depth (discard below 0), depth clamp a clamp; the scene and the light
# caps go through the same code, so a light cap's depth equals its surface's bit for bit (the lit pass is
# deferred: LIT_DEFERRED below).

SNAPPED_VERTEX = """
#version 430
out vec4 v_position;
""" + _POSITION + """
void main() { v_position = extended_position(); }
"""

SNAPPED_GEOMETRY = """
#version 430
layout(triangles) in;
layout(triangle_strip, max_vertices = 9) out;   // a triangle clipped by six planes: at most 9 corners
in vec4 v_position[];
uniform mat4 u_mvp;
uniform vec4 u_clip;           // world plane kept where >= 0; (0, 0, 0, 1) keeps everything
uniform vec2 u_viewport;       // the view's width, height in pixels
uniform vec4 u_raster;         // the GL viewport it is drawn in (x, y, width, height in pixels), wider
                               // than the view so that few triangles are clipped (passes.raster_viewport)
uniform vec4 u_window;         // that viewport shrunk by a quarter pixel on each side, in the view's
                               // normalised device coordinates: x0, y0, x1, y1 (Frame.raster_window)
uniform float u_w_min;         // clip-space w below which nothing is drawn (just in front of the eye)
flat out vec3 g_anchor;        // the emitted triangle's depth plane: a snapped corner (x, y, depth)
flat out vec4 g_slope;         // and d depth / d x, d depth / d y, each as a float pair (hi, lo): see emit
#ifdef HAND_OVER_MULTIPLICITY  // the counter's: its multiplicity, read here once instead of per fragment
layout(std430, binding = 0) readonly buffer Multiplicity { int multiplicity[]; };
uniform int u_first;           // first triangle of this draw in the light's index buffer
flat out float g_multiplicity;
float triangle_multiplicity;   // read once in main, written with every emitted vertex
#endif

const int MAX_CORNERS = 9;
const int PLANES = 6;
const float GRID = 256.0;      // llvmpipe's subpixel grid (8 bits)
vec4 corners[2][MAX_CORNERS];
float user[2][MAX_CORNERS];

float plane_value(int k, vec4 c, float u) {
    if (k == 0) return u;
    if (k == 1) return c.w - u_w_min;
    if (k == 2) return c.x - u_window.x * c.w;
    if (k == 3) return u_window.z * c.w - c.x;
    if (k == 4) return c.y - u_window.y * c.w;
    return u_window.w * c.w - c.y;
}

bool ordered(vec4 a, float ua, vec4 b, float ub) {   // a total order on corners: which end cuts an edge
    for (int i = 0; i < 4; i++) {
        if (a[i] != b[i]) return a[i] < b[i];
    }
    return ua <= ub;
}

vec3 window_corner(vec4 c) {    // snapped window x, y (exact in float: 8 fraction bits) and depth
    precise vec2 pixel = (c.xy / c.w * 0.5 + 0.5) * u_viewport;
    precise float depth = c.z / c.w * 0.5 + 0.5;
    return vec3(floor(pixel * GRID + 0.5) / GRID, depth);
}

// The corners as a strip (0, 1, n-1, 2, n-2, ...): each vertex from the third on closes one triangle and,
// as its provoking (last) vertex, carries that triangle's depth plane. The plane's slopes come from exact
// edge functions of the snapped corners (float64 holds their products exactly). They travel to the
// fragment shader as float pairs, high + low (48 bits): llvmpipe passes double outputs far more slowly
// (the count pass on zdm2's view: 155 -> 135 ms), and a slope off by 2^-48 of itself moves a depth by
// under 1e-8 across the 1920 pixels of a 480-pixel view's raster viewport even at 700 per pixel, below
// float32's 6e-8 near 1.
void emit(int count) {
    vec3 strip[MAX_CORNERS];
    for (int i = 0, low = 1, high = count - 1; i < count; i++) {
        int k = i == 0 ? 0 : (i % 2 == 1 ? low++ : high--);
        strip[i] = window_corner(corners[PLANES % 2][k]);
    }
    for (int i = 0; i < count; i++) {
        if (i >= 2) {
            dvec3 a = dvec3(strip[i - 2]), b = dvec3(strip[i - 1]), c = dvec3(strip[i]);
            precise double area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
            precise double dx = ((b.z - a.z) * (c.y - a.y) - (c.z - a.z) * (b.y - a.y)) / area;
            precise double dy = ((b.x - a.x) * (c.z - a.z) - (c.x - a.x) * (b.z - a.z)) / area;
            g_anchor = strip[i - 2];
            dvec2 slope = area != 0.0 ? dvec2(dx, dy) : dvec2(0.0);   // no area: no pixel is covered
            vec2 high = vec2(slope);
            g_slope = vec4(high, vec2(slope - dvec2(high)));
        }
        gl_Position = vec4((strip[i].xy - u_raster.xy) / u_raster.zw * 2.0 - 1.0, 0.0, 1.0);
        gl_PrimitiveID = gl_PrimitiveIDIn;
#ifdef HAND_OVER_MULTIPLICITY
        g_multiplicity = triangle_multiplicity;
#endif
        EmitVertex();
    }
    EndPrimitive();
}

void main() {
    int count = 3;
    bool clipped = false;
#ifdef HAND_OVER_MULTIPLICITY
    triangle_multiplicity = float(multiplicity[u_first + gl_PrimitiveIDIn]);
#endif
    for (int i = 0; i < 3; i++) {
        corners[0][i] = u_mvp * v_position[i];
        user[0][i] = dot(u_clip, v_position[i]);
    }
    for (int k = 0; k < PLANES; k++) {   // all corners outside one plane: nothing to draw
        int outside = 0;
        for (int i = 0; i < 3; i++) outside += plane_value(k, corners[0][i], user[0][i]) < 0.0 ? 1 : 0;
        if (outside == 3) return;
        clipped = clipped || outside > 0;
    }
    if (clipped) {
        for (int k = 0; k < PLANES; k++) {   // Sutherland-Hodgman, watertight: shared edges cut alike
            int from = k % 2, to = 1 - from, kept = 0;
            for (int i = 0; i < count; i++) {
                int j = (i + 1) % count;
                vec4 p = corners[from][i], q = corners[from][j];
                float up = user[from][i], uq = user[from][j];
                precise float dp = plane_value(k, p, up), dq = plane_value(k, q, uq);
                if (dp >= 0.0) {
                    corners[to][kept] = p; user[to][kept] = up; kept++;
                }
                if ((dp >= 0.0) != (dq >= 0.0)) {     // cut from the edge's first end in the total order
                    bool forward = ordered(p, up, q, uq);
                    vec4 a = forward ? p : q, b = forward ? q : p;
                    float ua = forward ? up : uq, ub = forward ? uq : up;
                    precise float da = forward ? dp : dq, db = forward ? dq : dp;
                    precise float t = da / (da - db);
                    corners[to][kept] = a + t * (b - a); user[to][kept] = ua + t * (ub - ua); kept++;
                }
            }
            count = kept;
            if (count < 3) return;
        }
    } else {
        for (int i = 0; i < 3; i++) corners[PLANES % 2][i] = corners[0][i];
    }
    emit(count);
}
"""

_UNPROJECT = """
uniform dmat4 u_inverse_mvp_d;
uniform vec2 u_viewport;
vec3 unprojected(float depth) {   // the point at this pixel's centre and window depth, unprojected in float64
    dvec4 ndc = dvec4(dvec2(gl_FragCoord.xy) / dvec2(u_viewport) * 2.0 - 1.0, double(depth) * 2.0 - 1.0, 1.0);
    dvec4 world = u_inverse_mvp_d * ndc;
    return vec3(world.xyz / world.w);
}
"""

_SNAPPED_FRAGMENT = """
#define SNAPPED 1
flat in vec3 g_anchor;
flat in vec4 g_slope;          // (hi.x, hi.y, lo.x, lo.y): the float64 slopes, 48 bits each
uniform int u_depth_clamp;     // 1: clamp depth to [0, 1] (GL_DEPTH_CLAMP); 0: drop what is before the near plane
float fragment_depth;
void snapped_depth() {
    vec2 offset = gl_FragCoord.xy - g_anchor.xy;   // exact: both on a 1/256 grid, under 2^15 px apart
    // float64: on a sliver the two slope terms are large and cancel; float32 here leaves impossible
    // (negative) counts where a volume side meets the surface it starts on. (Not float pairs: llvmpipe
    // lowers fma to a multiply and an add, so a product's rounding error cannot be had from it.)
    dvec2 slope = dvec2(g_slope.xy) + dvec2(g_slope.zw);
    precise double exact = double(g_anchor.z) + slope.x * double(offset.x) + slope.y * double(offset.y);
    float depth = float(exact);
    if (u_depth_clamp != 0) {
        depth = clamp(depth, 0.0, 1.0);
    } else if (depth < 0.0) {
        discard;
    }
    fragment_depth = min(depth, 1.0);
    gl_FragDepth = fragment_depth;
}
""" + _UNPROJECT + """
#define FRAGMENT_DEPTH() snapped_depth()
#define WORLD unprojected(fragment_depth)
#define SURFACE_DEPTH fragment_depth
"""

_RASTERISED_FRAGMENT = """
in vec3 v_world;
#define FRAGMENT_DEPTH()
#define WORLD v_world
#define SURFACE_DEPTH gl_FragCoord.z
"""

# -- Deferred lit pass (the snapped pipeline) --------------------------------------------------------------
#
# The lit pass must shade exactly the triangle the depth pass kept at each pixel, at the depth it kept. The
# standard pipeline draws the scene again with depth test ==, cheap behind llvmpipe's early depth test; the
# snapped pipeline would run its geometry shader over every scene triangle again and its fragment shader on
# every fragment (its depth write defeats the early test): about as long as the depth pass itself (the
# 1M-triangle bunny at 1280x720, z-pass: 510.6 of a 1,102.9 ms frame, bench/render.py --lit-drawn). So the
# snapped depth pass also writes, per pixel, the index of the triangle it kept and the depth it wrote
# (AMBIENT's ``surface``, into ``Targets.scene``), and the lit pass is one triangle over the screen that
# reads them: the same triangle, the same float depth unprojected by the same code (``unprojected``), the
# same shading (``lit_color``). Where several triangles tie at a pixel's depth, the first one drawn is lit
# once (the depth pass kept it), where the "==" test would light each.

DEFERRED_VERTEX = """
#version 430
void main() { gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0); }
"""

LIT_DEFERRED = """
#version 430
uniform sampler2D u_surface;   // per pixel: the depth pass's triangle (16-bit halves), its depth, 1 (0: none)
out vec4 color;
""" + _LIGHTING + _UNPROJECT + """
void main() {
    vec4 kept = texelFetch(u_surface, ivec2(gl_FragCoord.xy), 0);
    if (kept.a == 0.0 || counted_in_shadow()) discard;
    color = vec4(lit_color(int(kept.x) + 65536 * int(kept.y), unprojected(kept.z)), 0.0);
}
"""


# The fragment header of the snapped pipeline's depth-free draws: triangles whose depth test result is known
# without their depth (z-fail's light caps wholly beyond the near plane, its sides and dark caps wholly
# behind the visible surfaces: ``passes`` draws them with the depth test NEVER or ALWAYS), so the fragment
# shader does not compute it and the test runs before it.
_DEPTH_FREE_FRAGMENT = """
#define FRAGMENT_DEPTH()
"""


#: The snapped geometry shader of the counter's programs: it also hands the fragments their triangle's
#: multiplicity (``g_multiplicity``), which the fragment shader read from storage per fragment before — a
#: gather each fragment that cost a quarter of the count pass (z-pass-offset, counter: zdm2 58.1 -> 43.6
#: ms, zdm2-sun 219.8 -> 154.9 ms against a constant, a scratch A/B).
SNAPPED_GEOMETRY_COUNTER = SNAPPED_GEOMETRY.replace("#version 430\n",
                                                    "#version 430\n#define HAND_OVER_MULTIPLICITY\n", 1)


def fragment(source: str, snapped: bool, depth_free: bool = False) -> str:
    """A fragment shader for the rasteriser's own depth (the standard pipeline, ``VERTEX``) or for the
    snapped pipeline (``SNAPPED_VERTEX`` + ``SNAPPED_GEOMETRY``), there with the snapped depth or, for the
    count programs, ``depth_free``: the sources above use ``FRAGMENT_DEPTH()`` and ``WORLD``, which each
    variant defines (the depth-free one only the former: the count programs read no ``WORLD``)."""
    header = ("#define SNAPPED_PIPELINE\n" + (_DEPTH_FREE_FRAGMENT if depth_free else _SNAPPED_FRAGMENT) if snapped
              else _RASTERISED_FRAGMENT)
    return source.replace("#version 430\n", "#version 430\n" + header, 1)
