"""GLSL sources. One vertex shader serves every program (scene and volumes alike).

Why one shader: the depth pass, the lit pass and the light caps of the z-fail count must produce
bit-identical depths for the same triangle; ``invariant gl_Position`` guarantees that only when the same
expression computes it from the same inputs. The shader also does the Doom 3 BFG extrusion: a vertex with
w = 0 in the bake's extended buffer goes to the point at infinity ``(v.xyz * L.w - L.xyz, 0)`` — for the
scene's own vertices (w = 1) it is the identity, so the scene and the volumes share one vertex buffer. A
clamped caster's far vertices (and near-clamped ones' near vertices) are moved to their planes instead:
``in_moved``, a per-light attribute of positions computed in float64 on the CPU.

Per-triangle data (multiplicities, face normals, object ids) live in shader storage buffers indexed by
``gl_PrimitiveID``, which counts triangles from the start of each draw (``u_first`` adds the offset).
"""

VERTEX = """
#version 430
uniform mat4 u_mvp;
uniform vec4 u_light;
uniform vec4 u_clip;       // world-space plane, used only while GL_CLIP_DISTANCE0 is enabled
in vec4 in_vert;           // xyz, and w = 1 (finite) or 0 (extrude to infinity away from the light)
in vec4 in_moved;          // w = 2: xyz is where a near or clamp plane moves this copy (computed in float64 on
                           // the CPU, where the ray-plane intersection does not cancel); otherwise not moved
                           // (an unbound attribute reads (0, 0, 0, 1), so the flag cannot be w = 1)
out vec3 v_world;
out float gl_ClipDistance[1];
invariant gl_Position;
void main() {
    vec4 p;
    vec3 d = in_vert.xyz * u_light.w - u_light.xyz;
    if (in_moved.w > 1.5) {    // clamped volume: the point where the extrusion ray meets the plane
        p = vec4(in_moved.xyz, 1.0);
    } else if (in_vert.w > 0.5) {
        p = vec4(in_vert.xyz, 1.0);
    } else {
        p = vec4(d, 0.0);
    }
    v_world = in_vert.xyz;
    gl_ClipDistance[0] = dot(u_clip, p);
    gl_Position = u_mvp * p;
}
"""

_SURFACE = """
layout(std430, binding = 1) readonly buffer Faces { vec4 face[]; };   // xyz: unit normal, w: object id
const vec3 PALETTE[6] = vec3[6](vec3(0.80, 0.78, 0.74), vec3(0.85, 0.55, 0.35), vec3(0.45, 0.62, 0.85),
                                vec3(0.55, 0.78, 0.50), vec3(0.82, 0.70, 0.40), vec3(0.70, 0.55, 0.80));
vec3 albedo() { return PALETTE[int(face[gl_PrimitiveID].w) % 6]; }
vec3 visible_normal(vec3 eye, vec3 world) {   // the side of the flat triangle that the eye sees
    vec3 n = face[gl_PrimitiveID].xyz;
    return dot(n, eye - world) < 0.0 ? -n : n;
}
"""

AMBIENT = """
#version 430
in vec3 v_world;
uniform vec3 u_ambient;
out vec4 color;
""" + _SURFACE + """
void main() { color = vec4(albedo() * u_ambient, 1.0); }
"""

LIT = """
#version 430
in vec3 v_world;
uniform vec4 u_light;
uniform vec3 u_eye;
uniform vec3 u_light_color;
uniform int u_use_counter;
uniform sampler2D u_counts;
out vec4 color;
""" + _SURFACE + """
void main() {
    if (u_use_counter != 0 && abs(texelFetch(u_counts, ivec2(gl_FragCoord.xy), 0).r) > 0.5) discard;
    vec3 n = visible_normal(u_eye, v_world);
    vec3 l = normalize(u_light.xyz - v_world * u_light.w);
    vec3 v = normalize(u_eye - v_world);
    float diffuse = max(dot(n, l), 0.0);
    float specular = diffuse > 0.0 ? pow(max(dot(n, normalize(l + v)), 0.0), 48.0) : 0.0;
    color = vec4(u_light_color * (albedo() * diffuse + 0.3 * specular), 0.0);
}
"""

STENCIL_COUNT = """
#version 430
void main() { }
"""

COUNTER = """
#version 430
layout(std430, binding = 0) readonly buffer Multiplicity { int multiplicity[]; };
uniform int u_first;       // first triangle of this draw in the light's index buffer
uniform float u_sign;      // +1: front faces add (z-pass); -1: back faces add (z-fail)
uniform int u_absolute;    // 1: add |m| whatever the facing (the fill / wrap-bound measurement)
out float value;
void main() {
    float m = float(multiplicity[u_first + gl_PrimitiveID]);
    value = u_absolute != 0 ? abs(m) : (gl_FrontFacing ? m : -m) * u_sign;
}
"""
