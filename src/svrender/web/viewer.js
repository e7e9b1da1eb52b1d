// The svkit web viewer: the scene and its baked shadow volumes, drawn by svkit-three.js with WebGL2
// stencil operations, orbit controls and a light switcher.
//
// URL parameters (all optional): eye=X,Y,Z target=X,Y,Z up=X,Y,Z fov=DEGREES near=DISTANCE size=WxH fix the
// camera (default: the one `svkit render` uses, stored in the glTF's extras); light=I draws light I only;
// mask=1 draws light I's (default 0) shadow mask and publishes it as window.svkitMask = {width, height,
// data (base64 of the H×W red channel, row 0 at the top)} — what `svkit web-check` reads.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { SvkitRenderer, svkitContent, useInfiniteFar } from './svkit-three.js';

const params = new URLSearchParams(window.location.search);
const numbers = (name, count) => {
    const value = params.get(name);
    if (value === null) return null;
    const parts = value.split(',').map(Number);
    if (parts.length !== count || parts.some((x) => !Number.isFinite(x))) throw new Error(`bad ${name}=${value}`);
    return parts;
};

function rendererName(gl) {
    const debug = gl.getExtension('WEBGL_debug_renderer_info');
    return debug ? gl.getParameter(debug.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
}

function report(message) {
    document.getElementById('status').textContent = message;
}

async function main() {
    const gltf = await new GLTFLoader().loadAsync('scene.glb');
    const defaults = gltf.parser.json.extras.svkit.camera;
    const size = params.get('size') ? params.get('size').split('x').map(Number) : defaults.size;
    const [width, height] = size;
    const canvas = document.getElementById('view');
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, stencil: true, preserveDrawingBuffer: true,
                                               alpha: false });
    renderer.setPixelRatio(1);
    renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
    renderer.setSize(width, height, true);
    const gl = renderer.getContext();
    if (gl.getParameter(gl.STENCIL_BITS) < 8) throw new Error('this WebGL context has no 8-bit stencil buffer');
    const eye = numbers('eye', 3) || defaults.eye;
    const target = numbers('target', 3) || defaults.target;
    const up = numbers('up', 3) || defaults.up;
    const fov = params.get('fov') ? Number(params.get('fov')) : defaults.fov;
    const camera = new THREE.PerspectiveCamera(fov, width / height, 1, 2);
    camera.position.set(...eye);
    camera.up.set(...up);
    camera.lookAt(...target);
    const distance = Math.hypot(target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]);
    camera.near = params.get('near') ? Number(params.get('near')) : defaults.near_fraction * distance;
    useInfiniteFar(camera);
    camera.updateMatrixWorld(true);
    const content = svkitContent(gltf);
    const svkit = new SvkitRenderer(renderer, content);
    const chosen = params.get('light') === null ? null : Number(params.get('light'));
    if (params.get('mask') === '1') {
        svkit.mask(camera, chosen ?? 0);
        const pixels = new Uint8Array(width * height * 4);
        gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
        const red = new Uint8Array(width * height);
        for (let y = 0; y < height; y++) {
            for (let x = 0; x < width; x++) red[(height - 1 - y) * width + x] = pixels[4 * (y * width + x)];
        }
        let text = '';
        for (let i = 0; i < red.length; i += 0x8000) text += String.fromCharCode(...red.subarray(i, i + 0x8000));
        window.svkitMask = { width, height, data: btoa(text), stencilBits: gl.getParameter(gl.STENCIL_BITS),
                             renderer: rendererName(gl) };
        report(`mask of light ${chosen ?? 0} ready`);
        return;
    }
    const select = document.getElementById('lights');
    select.add(new Option('all lights', 'all'));
    content.lights.forEach((light, i) => select.add(new Option(`light ${i} (${light.kind})`, String(i))));
    if (chosen !== null) select.value = String(chosen);
    const controls = new OrbitControls(camera, canvas);
    controls.target.set(...target);
    const draw = () => {
        useInfiniteFar(camera);
        svkit.render(camera, select.value === 'all' ? null : [Number(select.value)]);
    };
    controls.addEventListener('change', draw);
    select.addEventListener('change', draw);
    controls.update();
    draw();
    report(`${content.objects.length} objects, ${content.lights.length} lights — drag to orbit, scroll to zoom`);
}

main().catch((error) => {
    report(`error: ${error.message}`);
    window.svkitError = error.message;
});
