"""Stencil shadow volumes from a bake as a technique beside shadow maps and planar shadows.

The passes themselves are ``Renderer.render`` (the method per light, fill, count, lit); this is the
technique's face towards the registry: its options (counting method, backend, whether to run the fill
measurement) and the ``render(camera, lights, clip)`` / ``release()`` every technique has.
"""

from .renderer import Renderer, RenderResult
from .techniques import register


@register("volumes", "exact stencil shadow volumes from the bake (default)",
          {"method": "auto", "backend": "stencil", "measure": True})
class VolumeShadows:
    def __init__(self, renderer: Renderer, method: str = "auto", backend: str = "stencil", measure: bool = True):
        self.renderer, self.method, self.backend, self.measure = renderer, method, backend, bool(measure)

    def render(self, camera, lights=None, clip=None) -> RenderResult:
        result = self.renderer.render(camera, self.method, self.backend, lights, measure=self.measure, clip=clip)
        result.stats.setdefault("technique", "volumes")
        return result

    def release(self) -> None:
        """Nothing of its own: the volumes' GPU buffers belong to the renderer, which reuses them."""
