"""svrender: draw svgeom bakes headless with stencil (or float-counter) shadow volumes, verified per pixel.

``render(bake, camera, method='auto', backend='stencil') -> RenderResult`` (image, mask, counts, stats);
``Camera``/``camera_rays`` fix the pixel convention the CPU ray caster shares; ``verify.verify_render``
compares a render with ray-cast ground truth. Importing this package needs no GL; rendering does
(``context.GLUnavailable`` says what to install).
"""

from . import planar, shadowmap, volumeshadows  # noqa: F401  (importing each registers its technique)
from .camera import Camera, camera_rays, default_camera
from .context import GLUnavailable
from .methods import METHODS
from .renderer import BACKENDS, Renderer, RenderResult, render
from .techniques import TECHNIQUES

__all__ = ["Camera", "camera_rays", "default_camera", "GLUnavailable", "render", "Renderer", "RenderResult",
           "METHODS", "BACKENDS", "TECHNIQUES"]
