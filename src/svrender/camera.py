"""The camera and the exact pixel convention shared by the GPU renderer and the CPU ray caster.

Convention (documented in docs/RENDER.md, and what ``camera_rays`` reproduces):

* right-handed look-at: forward ``f = normalize(target - eye)``, right ``s = normalize(f × up)``, true up
  ``u = s × f``; eye space has x = s, y = u, z = -f;
* vertical field of view ``fov`` degrees, aspect ``W / H``; perspective with the far plane at infinity
  (``P[2] = (0, 0, -1, -2 near)``, ``P[3] = (0, 0, -1, 0)``), so a point at infinity (w = 0) lands on
  depth 1 exactly and, with depth clamp, is never clipped;
* the ray of pixel (column i, row j), row 0 at the *top*, passes through NDC
  ``x = 2(i + 0.5)/W - 1``, ``y = 1 - 2(j + 0.5)/H``; GL rasterises at pixel centres with row 0 at the
  bottom, which is why the renderer flips rows on read-back and nothing else;
* the scene is clipped by the near plane, so a pixel's ray starts on the near plane (``camera_rays``
  returns those origins).

Default near plane: ``DEFAULT_NEAR_FRACTION`` of the eye–target distance (depth precision with an infinite
far plane is about ``z² / near · 2⁻²⁴``).
"""

from dataclasses import dataclass, field

import numpy as np

from svgeom.cull import box_corners
from svgeom.errors import BadInput

DEFAULT_NEAR_FRACTION = 0.01
DEFAULT_FOV = 45.0
DEFAULT_SIZE = (640, 480)


@dataclass
class Camera:
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov: float = DEFAULT_FOV  # vertical, degrees
    width: int = DEFAULT_SIZE[0]
    height: int = DEFAULT_SIZE[1]
    near: float | None = None  # None: DEFAULT_NEAR_FRACTION × |target − eye|

    def __post_init__(self):
        self.eye = np.asarray(self.eye, np.float64).reshape(3)
        self.target = np.asarray(self.target, np.float64).reshape(3)
        self.up = np.asarray(self.up, np.float64).reshape(3)
        self.width, self.height = int(self.width), int(self.height)
        if not (np.all(np.isfinite(self.eye)) and np.all(np.isfinite(self.target)) and np.all(np.isfinite(self.up))):
            raise BadInput("camera: eye, target and up must be finite")
        if np.linalg.norm(self.target - self.eye) == 0:
            raise BadInput("camera: eye and target coincide")
        forward = self.target - self.eye
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-12 * np.linalg.norm(forward) * np.linalg.norm(self.up):
            raise BadInput("camera: up is parallel to the view direction (or zero)")
        if not 0 < self.fov < 180:
            raise BadInput(f"camera: field of view {self.fov} must be in (0, 180) degrees")
        if self.width < 1 or self.height < 1 or self.width > 16384 or self.height > 16384:
            raise BadInput(f"camera: image size {self.width}x{self.height} is out of range")
        if self.near is None:
            self.near = DEFAULT_NEAR_FRACTION * float(np.linalg.norm(self.target - self.eye))
        self.near = float(self.near)
        if not (np.isfinite(self.near) and self.near > 0):
            raise BadInput(f"camera: near plane {self.near} must be a positive number")

    # -- frame -------------------------------------------------------------------------------------------
    def basis(self):
        """(s, u, f): right, true up and forward unit vectors."""
        f = self.target - self.eye
        f = f / np.linalg.norm(f)
        s = np.cross(f, self.up)
        s /= np.linalg.norm(s)
        return s, np.cross(s, f), f

    def view(self) -> np.ndarray:
        s, u, f = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection(self) -> np.ndarray:
        """Infinite-far perspective (OpenGL clip conventions)."""
        fy = 1.0 / np.tan(np.radians(self.fov) / 2)
        aspect = self.width / self.height
        p = np.zeros((4, 4))
        p[0, 0], p[1, 1] = fy / aspect, fy
        p[2, 2], p[2, 3] = -1.0, -2.0 * self.near
        p[3, 2] = -1.0
        return p

    def mvp(self) -> np.ndarray:
        return self.projection() @ self.view()

    def near_slab(self) -> np.ndarray:
        """(4,) homogeneous world plane, positive on points nearer to the eye plane than the near plane."""
        _, _, f = self.basis()
        return np.append(-f, self.near + f @ self.eye)

    def near_rectangle(self) -> np.ndarray:
        """(4, 3) world corners of the near-plane rectangle (the part of the near plane the image sees)."""
        s, u, f = self.basis()
        half_h = self.near * np.tan(np.radians(self.fov) / 2)
        half_w = half_h * self.width / self.height
        centre = self.eye + self.near * f
        return np.array([centre + sx * half_w * s + sy * half_h * u for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def frustum_planes(camera: Camera) -> np.ndarray:
    """(5, 4) world planes, positive inside the view frustum: the near plane and the four sides (the far
    plane is at infinity)."""
    _, _, f = camera.basis()
    corners = camera.near_rectangle() - camera.eye
    centre = f
    sides = []
    for i in range(4):
        normal = np.cross(corners[i], corners[(i + 1) % 4])
        normal *= np.sign(normal @ centre)
        sides.append(np.append(normal, -normal @ camera.eye))
    near = np.append(f, -(f @ camera.eye + camera.near))
    return np.array([near] + sides)


def boxes_in_view(camera: Camera, boxes: np.ndarray) -> np.ndarray:
    """(B,) bool for (B, 2, 3) boxes: False only where the box is wholly outside one frustum plane."""
    corners = box_corners(boxes)  # (B, 8, 3)
    planes = frustum_planes(camera)
    values = corners @ planes[:, :3].T + planes[:, 3]  # (B, 8, 5)
    return ~np.any(np.all(values < 0, axis=1), axis=1)


def camera_rays(camera: Camera):
    """(origins, directions), each (H·W, 3) float64, row-major with row 0 at the top.

    Directions are unit vectors through the pixel centres (the module's NDC convention); origins are where
    those rays cross the near plane, because the renderer clips the scene there.
    """
    s, u, f = camera.basis()
    tan_y = np.tan(np.radians(camera.fov) / 2)
    tan_x = tan_y * camera.width / camera.height
    x = 2 * (np.arange(camera.width) + 0.5) / camera.width - 1
    y = 1 - 2 * (np.arange(camera.height) + 0.5) / camera.height
    xx, yy = np.meshgrid(x, y)  # (H, W)
    d = f[None, :] + (xx.reshape(-1, 1) * tan_x) * s[None, :] + (yy.reshape(-1, 1) * tan_y) * u[None, :]
    # d · f == 1, so the near plane is at parameter `near` along the unnormalised d.
    origins = camera.eye[None, :] + camera.near * d
    directions = d / np.linalg.norm(d, axis=1, keepdims=True)
    return origins, directions


def scene_bounds(vertices: np.ndarray):
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2


def default_camera(bake, light_index: int = 0, size=DEFAULT_SIZE, fov: float = DEFAULT_FOV) -> Camera:
    """A camera that frames the whole scene from the side of light ``light_index``.

    The eye looks at the bounding-box centre from the light's direction turned by about 30° (seen exactly
    from the light, a scene shows no shadow), far enough that the bounding sphere fits the narrower field.
    A lone mesh (one object) has no ground to catch its shadow, only itself: it is seen turned about 50°
    from the light, so that its terminator and the shadows it casts on itself are in view.
    """
    centre, radius = scene_bounds(np.asarray(bake.vertices, np.float64))
    radius = max(radius, 1e-9)
    light = bake.volumes[light_index].light.homogeneous if bake.volumes else np.array([0.0, 1.0, 0.0, 0.0])
    toward = light[:3] - centre * light[3]
    toward = toward / np.linalg.norm(toward) if np.linalg.norm(toward) > 0 else np.array([0.0, 0.0, 1.0])
    up = np.array([0.0, 1.0, 0.0]) if abs(toward[1]) < 0.95 else np.array([0.0, 0.0, 1.0])
    side = np.cross(toward, up)
    side /= np.linalg.norm(side)
    turn = 1.2 if len(getattr(bake, "object_names", ())) == 1 else 0.6
    direction = toward + turn * side + 0.3 * up
    direction /= np.linalg.norm(direction)
    width, height = size
    half = np.radians(fov) / 2
    narrow = min(half, np.arctan(np.tan(half) * width / height))
    distance = 1.1 * radius / np.sin(narrow)
    return Camera(centre + distance * direction, centre, up, fov, width, height)


def camera_for(bake, eye=None, target=None, up=None, fov: float = DEFAULT_FOV, size=DEFAULT_SIZE,
               near: float | None = None) -> Camera:
    """The camera a user means by what they gave: with no ``eye`` the default camera (``default_camera``;
    ``target``, ``up`` and ``near`` still apply); with an ``eye`` and no ``target``, looking at the scene's
    centre; ``up`` defaults to +y."""
    width, height = size
    if eye is None:
        camera = default_camera(bake, size=(width, height), fov=fov)
        if target is None and up is None and near is None:
            return camera
        return Camera(camera.eye, camera.target if target is None else target, camera.up if up is None else up,
                      fov, width, height, near)
    if target is None:
        target, _ = scene_bounds(np.asarray(bake.vertices, np.float64))
    return Camera(eye, target, np.array([0.0, 1.0, 0.0]) if up is None else up, fov, width, height, near)
