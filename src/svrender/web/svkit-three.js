// svkit-three.js — draw svkit shadow volumes in any three.js app (the reference loader for engines).
//
// Input: a glTF written by `svkit export OUT.glb` (or `svkit web`), loaded with three's GLTFLoader. Its
// layout (docs/FORMAT.md, "glTF export"): scene objects (mesh extras svkit.object, svkit.role), and per
// light a mesh "light<i> volume" whose primitives share the light's extended vertex buffer: POSITION, and
// _EXTRUDE = 1 where the vertex goes to infinity, to (p · L.w − L.xyz, 0). Each primitive is one draw
// range: extras svkit.role (side, light_cap, dark_cap), svkit.multiplicity (draw it that many times) and
// svkit.front_face ("cw": its winding is reversed, so its count sign is too).
//
// Counting: z-fail (Carmack's reverse) against an infinite far plane (`useInfiniteFar`), so points at
// infinity (w = 0) are never clipped: back faces +1, front faces −1 where the depth test fails. The count
// is exact for any eye position. The lit pass adds a light only where the stencil is 0.
//
// Every program here computes gl_Position with the same expression from the same inputs (`invariant`),
// so a light cap — a scene triangle, drawn in the scene's own vertex order — fails the depth test against
// its own surface exactly as svkit's renderer requires.

import * as THREE from 'three';

THREE.ColorManagement.enabled = false;  // svkit's colours are the framebuffer's values, as in svrender

export const PALETTE = [[0.80, 0.78, 0.74], [0.85, 0.55, 0.35], [0.45, 0.62, 0.85], [0.55, 0.78, 0.50],
                        [0.82, 0.70, 0.40], [0.70, 0.55, 0.80]];
export const AMBIENT = [0.22, 0.22, 0.25];  // svrender.passes.AMBIENT
export const LIGHT_COLOR = [0.8, 0.8, 0.76];
export const BACKGROUND = [0.10, 0.11, 0.13];  // svrender.passes.BACKGROUND

const VERTEX = `
precision highp float;
invariant gl_Position;
uniform mat4 projectionMatrix;
uniform mat4 viewMatrix;
uniform vec4 u_light;
in vec3 position;
#ifdef VOLUME
in float _extrude;
#endif
out vec3 v_world;
void main() {
    vec4 p = vec4(position, 1.0);
#ifdef VOLUME
    if (_extrude > 0.5) p = vec4(position * u_light.w - u_light.xyz, 0.0);
#endif
    v_world = position;
    gl_Position = projectionMatrix * (viewMatrix * p);
}`;

const SURFACE = `
precision highp float;
uniform vec3 u_albedo;
uniform vec3 u_eye;
uniform vec4 u_light;
uniform vec3 u_spot_axis;
uniform vec2 u_spot_cone;
uniform vec3 u_color;
uniform int u_mode;          // 0 ambient, 1 lit, 2 mask (u_color.r is written as is)
in vec3 v_world;
out vec4 color;
float spot_factor(vec3 world) {
    if (u_spot_cone.x == 0.0) return 1.0;
    float t = clamp(dot(u_spot_axis, normalize(world - u_light.xyz)) * u_spot_cone.x + u_spot_cone.y, 0.0, 1.0);
    return t * t;
}
void main() {
    if (u_mode == 2) { color = vec4(u_color, 1.0); return; }
    if (u_mode == 0) { color = vec4(u_albedo * u_color, 1.0); return; }
    vec3 n = normalize(cross(dFdx(v_world), dFdy(v_world)));
    if (dot(n, u_eye - v_world) < 0.0) n = -n;
    vec3 l = normalize(u_light.xyz - v_world * u_light.w);
    vec3 v = normalize(u_eye - v_world);
    float diffuse = max(dot(n, l), 0.0);
    float specular = diffuse > 0.0 ? pow(max(dot(n, normalize(l + v)), 0.0), 48.0) : 0.0;
    color = vec4(spot_factor(v_world) * u_color * (u_albedo * diffuse + 0.3 * specular), 0.0);
}`;

const COUNT_FRAGMENT = `
precision highp float;
out vec4 color;
void main() { color = vec4(0.0); }`;

/** KHR_lights_punctual's cone falloff as (axis, scale, offset); no cone: scale 0, offset 1. */
export function coneUniforms(light) {
    if (!light.spot) return { axis: new THREE.Vector3(0, 0, 1), cone: new THREE.Vector2(0, 1) };
    const scale = 1 / Math.max(1e-3, Math.cos(light.spot.inner_cone) - Math.cos(light.spot.outer_cone));
    return { axis: new THREE.Vector3(...light.spot.direction),
             cone: new THREE.Vector2(scale, -Math.cos(light.spot.outer_cone) * scale) };
}

/** Make `camera`'s projection reach infinity (the far plane at w = 0), as svkit's renderer does. */
export function useInfiniteFar(camera) {
    camera.updateProjectionMatrix();
    const e = camera.projectionMatrix.elements;
    e[10] = -1;
    e[14] = -2 * camera.near;
    camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
}

function surfaceMaterial(mode, uniforms, extra = {}) {
    return new THREE.RawShaderMaterial({
        glslVersion: THREE.GLSL3, vertexShader: VERTEX, fragmentShader: SURFACE, side: THREE.DoubleSide,
        uniforms: { u_mode: { value: mode }, u_light: { value: new THREE.Vector4(0, 0, 0, 1) },
                    u_spot_axis: { value: new THREE.Vector3(0, 0, 1) }, u_spot_cone: { value: new THREE.Vector2(0, 1) },
                    u_eye: { value: new THREE.Vector3() }, u_color: { value: new THREE.Color(1, 1, 1) },
                    ...uniforms },
        depthFunc: THREE.LessDepth, ...extra,
    });
}

function countMaterial(light, face, increment) {
    const op = increment ? THREE.IncrementWrapStencilOp : THREE.DecrementWrapStencilOp;
    return new THREE.RawShaderMaterial({
        glslVersion: THREE.GLSL3, vertexShader: '#define VOLUME\n' + VERTEX, fragmentShader: COUNT_FRAGMENT,
        uniforms: { u_light: { value: new THREE.Vector4(...light.vector) } },
        side: face, colorWrite: false, depthWrite: false, depthTest: true, depthFunc: THREE.LessDepth,
        stencilWrite: true, stencilFunc: THREE.AlwaysStencilFunc, stencilRef: 0, stencilFuncMask: 0xff,
        stencilWriteMask: 0xff, stencilFail: THREE.KeepStencilOp, stencilZFail: op,
        stencilZPass: THREE.KeepStencilOp,
    });
}

/**
 * The scene objects and per-light volumes of a loaded svkit glTF (`gltf` from GLTFLoader).
 * Returns { objects: [{geometry, object, role}], lights: [{vector, kind, spot, ranges: [{geometry, role,
 * multiplicity, frontFace}]}] }.
 */
export function svkitContent(gltf) {
    const objects = [], lights = new Map();
    gltf.scene.updateMatrixWorld(true);
    gltf.scene.traverse((node) => {
        if (!node.isMesh) return;
        const info = node.userData.svkit || {};
        if (info.vector !== undefined) {
            if (!lights.has(info.light)) {
                lights.set(info.light, { index: info.light, vector: info.vector, kind: info.kind, spot: info.spot,
                                          ranges: [] });
            }
            const range = node.geometry.userData.svkit;
            lights.get(info.light).ranges.push({ geometry: node.geometry, role: range.role,
                                                 multiplicity: range.multiplicity,
                                                 frontFace: range.front_face });
        } else if (info.object !== undefined) {
            objects.push({ geometry: node.geometry, object: info.object, role: info.role });
        }
    });
    return { objects, lights: [...lights.values()].sort((a, b) => a.index - b.index) };
}

/** A three.Scene drawing one light's z-fail count into the stencil buffer (each range m times). */
export function countScene(light) {
    const scene = new THREE.Scene();
    for (const range of light.ranges) {
        const reversed = range.frontFace === 'cw';
        // z-fail: back faces +1, front faces −1 where the depth test fails; a reversed range swaps them.
        for (const [face, increment] of [[THREE.BackSide, !reversed], [THREE.FrontSide, reversed]]) {
            const material = countMaterial(light, face, increment);
            for (let k = 0; k < range.multiplicity; k++) {
                const mesh = new THREE.Mesh(range.geometry, material);
                mesh.frustumCulled = false;  // its w = 0 corners are outside any finite bounding sphere
                scene.add(mesh);
            }
        }
    }
    return scene;
}

/** A three.Scene of the scene objects with one material per object made by `make(albedo)`. */
export function surfaceScene(objects, make) {
    const scene = new THREE.Scene();
    for (const item of objects) {
        const mesh = new THREE.Mesh(item.geometry, make(PALETTE[item.object % PALETTE.length]));
        mesh.frustumCulled = false;
        scene.add(mesh);
    }
    return scene;
}

/**
 * Renders svkit frames: depth + ambient, then per light the z-fail count and the lit pass where the
 * stencil is 0; `mask(index)` draws light `index`'s shadow mask instead (red channel: 255 no geometry,
 * 1 shadowed, 0 lit — svkit render --mask's convention).
 */
export class SvkitRenderer {
    constructor(renderer, content) {
        this.renderer = renderer;
        this.content = content;
        this.ambient = surfaceScene(content.objects, (albedo) => surfaceMaterial(0, {
            u_albedo: { value: new THREE.Vector3(...albedo) }, u_color: { value: new THREE.Color(...AMBIENT) } }));
        this.lit = surfaceScene(content.objects, (albedo) => surfaceMaterial(1, {
            u_albedo: { value: new THREE.Vector3(...albedo) }, u_color: { value: new THREE.Color(...LIGHT_COLOR) } },
            { depthWrite: false, depthFunc: THREE.EqualDepth, blending: THREE.CustomBlending,
              blendEquation: THREE.AddEquation, blendSrc: THREE.OneFactor, blendDst: THREE.OneFactor, stencilWrite: true,
              stencilWriteMask: 0x00, stencilFunc: THREE.EqualStencilFunc, stencilRef: 0 }));
        this.maskScenes = [0, 1].map((shadowed) => surfaceScene(content.objects, () => surfaceMaterial(2, {
            u_color: { value: new THREE.Color(shadowed / 255, 0, 0) } },
            { depthWrite: false, depthFunc: THREE.EqualDepth, stencilWrite: true, stencilWriteMask: 0x00,
              stencilFunc: shadowed ? THREE.NotEqualStencilFunc : THREE.EqualStencilFunc, stencilRef: 0 })));
        this.counts = content.lights.map(countScene);
        renderer.autoClear = false;
    }

    _depthAmbient(camera, background) {
        const r = this.renderer;
        r.setClearColor(new THREE.Color(...background), 1);
        r.clear(true, true, true);
        this._eye(this.ambient, camera);
        r.render(this.ambient, camera);
    }

    _eye(scene, camera, light) {
        const cone = light ? coneUniforms(light) : null;
        scene.traverse((node) => {
            if (!node.isMesh) return;
            const u = node.material.uniforms;
            u.u_eye.value.copy(camera.position);
            if (light) {
                u.u_light.value.set(...light.vector);
                u.u_spot_axis.value.copy(cone.axis);
                u.u_spot_cone.value.copy(cone.cone);
            }
        });
    }

    /** One frame with the lights whose indices are in `which` (default all). */
    render(camera, which = null) {
        const r = this.renderer;
        this._depthAmbient(camera, BACKGROUND);
        this.content.lights.forEach((light, i) => {
            if (which !== null && !which.includes(i)) return;
            r.clearStencil();
            r.render(this.counts[i], camera);
            this._eye(this.lit, camera, light);
            r.render(this.lit, camera);
        });
    }

    /** Light `index`'s shadow mask in the red channel (see the class comment). */
    mask(camera, index) {
        const r = this.renderer;
        this._depthAmbient(camera, [1, 0, 0]);
        r.clearStencil();
        r.render(this.counts[index], camera);
        for (const scene of this.maskScenes) r.render(scene, camera);
    }
}
