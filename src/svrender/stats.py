"""What a frame reports: typed records of its passes, its lights and its totals.

Every technique fills one ``RenderStats``: a ``PassStats`` per GL pass (what it drew and what it cost), a
``LightStats`` per light (each technique's own subclass: what it decided for that light and what that
cost on the CPU) and the pixel counts; the frame's totals are derived from the passes, never copied.
``to_dict`` gives the ``--stats`` JSON documented in docs/RENDER.md, and each record says in words what
the CLI's table shows (``LightStats.summary``), so no reader has to guess a technique from which keys a
dict holds.
"""

from dataclasses import asdict, dataclass, field, fields
from typing import ClassVar


def _plain(value):
    """``value`` as JSON-ready data: records as their dicts, tuples as lists."""
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def record_dict(record, renamed: dict | None = None, skip: tuple = ()) -> dict:
    """A dataclass record's fields as a dict, without the None ones and those in ``skip``, keys renamed
    by ``renamed``; ``figures`` (a record's free-form extras) are merged in at the top level."""
    out = {}
    for f in fields(record):
        value = getattr(record, f.name)
        if f.name in skip or value is None:
            continue
        if f.name == "figures":
            out.update(_plain(value))
        else:
            out[(renamed or {}).get(f.name, f.name)] = _plain(value)
    return out


@dataclass
class FillFigures:
    """What a count pass rasterised: ``volume_fragments`` (from the fill pass, with multiplicity for the
    stencil, once per triangle for the counter; None without one), ``count_updates`` (fragments that
    changed the count; None where that cannot be told) and ``depth_test_passed`` (its samples query)."""

    volume_fragments: int | None
    count_updates: int | None
    depth_test_passed: int

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class PassStats:
    """One GL pass: its name, the light it drew for (None: all), draw calls, wall time (bracketed by
    glFinish) and GPU time (time-elapsed query). ``method``/``backend``/``fill``: a count pass's; ``figures``:
    what only this kind of pass measures (a fill pass's fragments, a shadow map's size), reported as they
    are. ``in_frame``: counted in the frame's totals — False for what an engine would not draw (the fill
    measurement, the shadow-map fraction read for the mask). ``reflection``: drawn for a mirror's image."""

    name: str
    draw_calls: int
    wall_ms: float
    gpu_ms: float
    light: int | None = None
    method: str | None = None
    backend: str | None = None
    fill: FillFigures | None = None
    figures: dict = field(default_factory=dict)
    in_frame: bool = True
    reflection: bool = False

    @property
    def fragments(self) -> int | None:
        """The volume fragments the table shows: a count pass's (from its fill), a fill pass's weighted."""
        if self.fill is not None:
            return self.fill.volume_fragments
        return self.figures.get("volume_fragments_weighted")

    def to_dict(self) -> dict:
        out = record_dict(self, {"name": "pass"}, skip=("in_frame", "reflection"))
        if self.reflection:
            out["reflection"] = True
        return out


@dataclass
class LightStats:
    """One light of a frame: its index into the bake's volumes and the CPU time the technique spent on it
    before drawing (``cpu_ms``, reported in the JSON under the name of that work, ``cpu_key``). Techniques
    subclass it with what they decided."""

    light: int
    cpu_ms: float
    cpu_key: ClassVar[str] = "cpu_ms"

    @property
    def shows(self) -> str:
        """What the frame label calls how this light's shadow was made."""
        return "shadow"

    def summary(self, settings: dict) -> str:
        """One line for the CLI's stats table (``settings``: the frame's, ``RenderStats.settings``)."""
        return f"light {self.light}: {self.shows}"

    def to_dict(self) -> dict:
        return record_dict(self, {"cpu_ms": self.cpu_key})


@dataclass
class FrameStats:
    """The frame's totals over the passes counted in it, and the CPU work before them."""

    gpu_ms: float
    wall_ms: float
    draw_calls: int
    cpu_ms: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class MirrorStats:
    """A planar mirror in the frame: its plane, triangles, opacity, the pixels it covers, the reflected eye,
    the clip plane of the reflected frame and that frame's own stats."""

    plane: list
    triangles: int
    opacity: float
    pixels: int
    reflected_eye: list
    clip: list
    reflection_stats: "RenderStats"

    def to_dict(self) -> dict:
        return record_dict(self)


@dataclass
class RenderStats:
    """Everything a frame reports. ``settings``: what the technique ran with (reported at the top level of
    the JSON: a volume frame's backend, requested method and depth mode; a shadow map's size and filter;
    a planar shadow's plane); ``pixels``: covered and shadowed-by-light-0 counts."""

    technique: str
    size: tuple[int, int]
    gl: dict
    settings: dict = field(default_factory=dict)
    passes: list[PassStats] = field(default_factory=list)
    lights: list[LightStats] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    covered: int = 0
    shadowed_light0: int = 0
    mirror: MirrorStats | None = None

    @property
    def frame(self) -> FrameStats:
        counted = [p for p in self.passes if p.in_frame]
        return FrameStats(gpu_ms=sum(p.gpu_ms for p in counted), wall_ms=sum(p.wall_ms for p in counted),
                          draw_calls=sum(p.draw_calls for p in counted),
                          cpu_ms=sum(light.cpu_ms for light in self.lights))

    def passes_named(self, name: str, light: int | None = None) -> list[PassStats]:
        """The passes called ``name`` (of ``light``, if given), in drawing order."""
        return [p for p in self.passes if p.name == name and (light is None or p.light == light)]

    def to_dict(self) -> dict:
        out = {"technique": self.technique, "size": list(self.size), "gl": dict(self.gl), **_plain(self.settings),
               "passes": _plain(self.passes), "lights": _plain(self.lights), "warnings": list(self.warnings),
               "frame": self.frame.to_dict(),
               "pixels": {"covered": self.covered, "shadowed_light0": self.shadowed_light0}}
        if self.mirror is not None:
            out["mirror"] = self.mirror.to_dict()
        return out
