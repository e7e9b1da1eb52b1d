"""What a scene file (``svgeom.scene``) tells the renderer: its render settings, checked against svrender's
own lists, and its camera as a ``Camera``.

svgeom reads the file but knows no GL, so it keeps ``[render]``'s method, backend and depth as strings;
this module owns the check that they name real ones (one line naming the file and the key).
"""

from svgeom.errors import BadInput

from .camera import Camera, default_camera
from .methods import METHODS
from .renderer import BACKENDS, DEPTH_MODES


def checked_settings(scene):
    """The scene's ``RenderSettings``, each name checked; BadInput naming ``render.KEY`` otherwise."""
    settings = scene.render
    for key, allowed in (("method", METHODS), ("backend", BACKENDS), ("depth", DEPTH_MODES)):
        value = getattr(settings, key)
        if value not in allowed:
            raise BadInput(f"{scene.path}: render.{key}: expected one of {', '.join(allowed)}, got {value!r}")
    return settings


def scene_view(scene, bake, which: str | None = None, size=None, near=None) -> Camera:
    """The scene's camera ``which`` (default: ``[render].camera``, else its first) at ``size`` (default:
    ``[render].size``); svkit's default camera for ``bake`` when the scene has none. ``near`` overrides."""
    width, height = scene.render.size if size is None else size
    chosen = scene.camera(which)
    if chosen is None:
        camera = default_camera(bake, size=(width, height))
        return camera if near is None else Camera(camera.eye, camera.target, camera.up, camera.fov, width, height,
                                                  near)
    return camera_of(chosen, (width, height), near)


def camera_of(chosen, size, near=None) -> Camera:
    """A ``Camera`` of ``size`` from a scene's or a glTF file's camera (``svgeom.gltf_scene.SceneCamera``);
    ``near`` overrides its own near plane."""
    return Camera(chosen.eye, chosen.target, chosen.up, chosen.fov, *size, chosen.near if near is None else near)
