"""The three counting methods as small objects: what each draws, under which raster state, and how it
counts — so the passes ask the method instead of comparing its name.

* **z-pass**: counts the volume surfaces between the near plane and the visible point (front +1, back −1
  on depth pass); draws the sides only, clipped at the near plane like the scene. Exact iff the near-plane
  rectangle is outside every volume (``methods.choose_method`` proves it before picking it).
* **z-fail**: counts the surfaces behind the visible point (back +1, front −1 on depth fail); draws sides
  and dark caps depth-clamped and light caps exactly as the scene triangles they lie on.
* **z-pass-offset**: z-pass from the eye itself — sides depth-clamped (nothing clipped at the near plane),
  the count started at the eye's own count, and the light caps' part between the eye and the near plane.
"""

from dataclasses import dataclass

from svgeom.volumes import DARK_CAP, LIGHT_CAP, SIDE


@dataclass(frozen=True)
class CountingMethod:
    name: str
    roles: frozenset  # the draw-range roles it draws
    behind: bool  # counts the crossings behind the visible point (z-fail) rather than in front of it
    from_eye: bool  # the count starts at the eye's own count, so nothing may be clipped at the near plane

    def raster_state(self, role: int) -> tuple[bool, bool]:
        """(depth clamp, near-slab clip) for a range of ``role``.

        Sides: clamped (nothing clipped at the near plane or at infinity) except in textbook z-pass, which
        counts from the near plane. Dark caps: clamped (they lie at infinity, depth 1). Light caps: z-fail
        draws them unclamped, so they are clipped and rasterised exactly like the scene triangles they
        coincide with; z-pass-offset draws only their part between the eye and the near plane (clamped, so
        at depth 0: always in front of the near-clipped scene), because there a scene triangle the near
        plane cut away lies between the eye and the visible surface and must be counted.
        """
        if role == LIGHT_CAP:
            return (True, True) if self.from_eye else (False, False)
        if role == DARK_CAP:
            return True, False
        return self.behind or self.from_eye, False

    @property
    def slab_clipped(self) -> frozenset:
        """The roles it draws clipped to the slab between the eye and the near plane (``raster_state``)."""
        return frozenset(role for role in self.roles if self.raster_state(role)[1])

    @property
    def stencil_ops(self) -> list[tuple[str, str, str, str]]:
        """``glStencilOpSeparate`` arguments (face, stencil fail, depth fail, depth pass)."""
        if self.behind:
            return [("back", "keep", "incr_wrap", "keep"), ("front", "keep", "decr_wrap", "keep")]
        return [("front", "keep", "keep", "incr_wrap"), ("back", "keep", "keep", "decr_wrap")]

    @property
    def counter_depth_test(self) -> str:
        """The counter's depth test: a blended fragment must pass it, so "depth fail" is its complement."""
        return ">=" if self.behind else "<"

    @property
    def counter_sign(self) -> float:
        """+1: front faces add (counting in front); −1: back faces add (counting behind)."""
        return -1.0 if self.behind else 1.0

    def count_updates(self, depth_test_passed: int, fragments: int | None) -> int | None:
        """Stencil fragments that changed the count: those passing the depth test in front, the others
        behind (unknown without the fill measurement's total)."""
        if not self.behind:
            return depth_test_passed
        return None if fragments is None else fragments - depth_test_passed


COUNTING = {
    "zpass": CountingMethod("zpass", frozenset({SIDE}), behind=False, from_eye=False),
    "zfail": CountingMethod("zfail", frozenset({SIDE, LIGHT_CAP, DARK_CAP}), behind=True, from_eye=False),
    "zpass-offset": CountingMethod("zpass-offset", frozenset({SIDE, LIGHT_CAP}), behind=False, from_eye=True),
}
