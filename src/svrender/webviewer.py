"""The web viewer (``svkit web``) and the browser check (``svkit web-check``).

``write_viewer`` makes a self-contained directory — ``index.html``, ``viewer.js``, the loader
``svkit-three.js``, ``scene.glb`` (svkit's glTF layout, ``gltf_export``) and three.js vendored from npm
``three`` (pinned in ``web/package.json``, MIT licence in ``vendor/three/LICENSE``) — that any static file
server can serve (``python -m http.server``). It is staged in a temporary directory and renamed into place,
so a failed write leaves nothing behind.

``browser_mask`` serves such a directory on 127.0.0.1 and has headless Chromium (Debian's ``chromium``,
driven by ``playwright``; WebGL2 through ANGLE's SwiftShader) draw one light's shadow mask with the camera
given in the URL; the page publishes the red channel of its framebuffer (255 no geometry, 1 shadowed, 0
lit), which is returned as svkit's mask array.
"""

import base64
import functools
import http.server
import json
import os
import shutil
import tempfile
import threading
import urllib.parse
from pathlib import Path

import numpy as np

from svgeom.errors import BadInput

from .camera import DEFAULT_NEAR_FRACTION, Camera, default_camera
from .gltf_export import glb_bytes, gltf_parts

ASSETS = Path(__file__).with_name("web")
#: Chromium's flags for WebGL2 without a GPU: ANGLE on SwiftShader (8 stencil bits, EXT_depth_clamp).
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
#: What the page publishes when it is done (viewer.js): the mask, or the error that stopped it.
PUBLISHED = "(window.svkitError !== undefined ? {error: window.svkitError} : window.svkitMask)"


def viewer_document(bake, camera: Camera | None = None) -> bytes:
    """``scene.glb`` of the viewer: the glTF layout plus the default camera in ``extras.svkit.camera``."""
    camera = camera or default_camera(bake)
    document, data = gltf_parts(bake)
    document["extras"]["svkit"]["camera"] = {
        "eye": camera.eye.tolist(), "target": camera.target.tolist(), "up": camera.up.tolist(),
        "fov": camera.fov, "size": [camera.width, camera.height], "near_fraction": DEFAULT_NEAR_FRACTION}
    return glb_bytes(document, data)


def write_viewer(bake, directory, camera: Camera | None = None) -> Path:
    """Write the viewer of ``bake`` into ``directory`` (created; an existing one must be empty)."""
    directory = Path(directory)
    if directory.exists() and (not directory.is_dir() or any(directory.iterdir())):
        raise BadInput(f"{directory}: exists and is not an empty directory")
    parent = directory.parent if str(directory.parent) else Path(".")
    if not parent.is_dir():
        raise BadInput(f"{directory}: directory {parent} does not exist")
    scene = viewer_document(bake, camera)
    staging = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=parent))
    try:
        shutil.copytree(ASSETS, staging, dirs_exist_ok=True)
        (staging / "scene.glb").write_bytes(scene)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)
        if directory.exists():
            directory.rmdir()
        os.replace(staging, directory)
    except OSError as error:
        raise BadInput(f"{directory}: cannot write ({error.strerror or error})") from None
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return directory


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, ".js": "text/javascript",
                      ".mjs": "text/javascript", ".glb": "model/gltf-binary"}

    def log_message(self, *args):  # the browser check prints its own result, not a request log
        pass


def chromium_path() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    raise BadInput("Chromium is not installed (Debian: apt-get install chromium; `make test` installs it)")


def camera_query(camera: Camera, light: int) -> str:
    values = {"mask": "1", "light": str(light), "eye": ",".join(repr(float(x)) for x in camera.eye),
              "target": ",".join(repr(float(x)) for x in camera.target),
              "up": ",".join(repr(float(x)) for x in camera.up), "fov": repr(float(camera.fov)),
              "near": repr(float(camera.near)), "size": f"{camera.width}x{camera.height}"}
    return urllib.parse.urlencode(values)


def browser_mask(directory, camera: Camera, light: int = 0, timeout_s: float = 60.0) -> tuple[np.ndarray, dict]:
    """((H, W) uint8 mask, info) of light ``light`` drawn by headless Chromium from the viewer in
    ``directory`` (``write_viewer``) with ``camera``."""
    try:
        from playwright.sync_api import Error as PlaywrightError  # noqa: PLC0415  (only the browser check needs it)
        from playwright.sync_api import sync_playwright  # noqa: PLC0415  (the same)
    except ImportError:
        raise BadInput("the browser check needs playwright (pip install playwright)") from None
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{server.server_address[1]}/index.html?{camera_query(camera, light)}"
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True,
                                                 chromium_sandbox=False)
            try:
                page = browser.new_page(viewport={"width": camera.width + 20, "height": camera.height + 80})
                page.goto(url)
                page.wait_for_function(f"{PUBLISHED} !== undefined", timeout=timeout_s * 1000)
                result = page.evaluate(PUBLISHED)
            finally:
                browser.close()
    except PlaywrightError as error:
        raise BadInput(f"browser check: {str(error).splitlines()[0]}") from None
    finally:
        server.shutdown()
        server.server_close()
    if "error" in result:
        raise BadInput(f"browser check: the page failed ({result['error']})")
    mask = np.frombuffer(base64.b64decode(result["data"]), np.uint8).reshape(result["height"], result["width"])
    info = {key: result[key] for key in ("stencilBits", "renderer")}
    return mask.copy(), info


def viewer_summary(directory) -> dict:
    """What a written viewer holds (for the CLI's report)."""
    directory = Path(directory)
    scene = (directory / "scene.glb").read_bytes()
    length = int.from_bytes(scene[12:16], "little")
    document = json.loads(scene[20:20 + length])
    files = sorted(str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file())
    return {"files": files, "bytes": sum((directory / f).stat().st_size for f in files),
            "lights": len(document["extensions"]["KHR_lights_punctual"]["lights"])}
