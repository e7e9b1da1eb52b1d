"""Render techniques as peers, in one registry that the CLI and ``compare`` read their choices from.

A technique is a class built on a ``Renderer`` (which owns what techniques share: the context, the render
targets, the scene's buffers) with ``render(camera, lights, clip) -> RenderResult`` and ``release()``. Its
module registers it with ``register`` — a name, a one-line summary and the options it takes, with their
defaults (``REQUIRED`` for none) — so adding a technique is one new module imported by the package, and
nothing else: ``svkit render --technique`` offers it, ``build`` validates its options.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

from svgeom.errors import BadInput

#: The default of an option that must be given.
REQUIRED = object()


@dataclass(frozen=True)
class Technique:
    name: str
    summary: str
    build: Callable  # (renderer, **options) -> an object with render(camera, lights, clip) and release()
    options: dict = field(default_factory=dict)  # option name -> default (REQUIRED: must be given)


TECHNIQUES: dict[str, Technique] = {}


def register(name: str, summary: str, options: dict | None = None):
    """Class decorator: register the decorated class (its constructor takes the renderer and the options)."""

    def decorate(cls):
        TECHNIQUES[name] = Technique(name, summary, cls, dict(options or {}))
        return cls

    return decorate


def owner_of(option: str) -> list[str]:
    """The techniques that take ``option``."""
    return [t.name for t in TECHNIQUES.values() if option in t.options]


def build(renderer, name: str, options: dict):
    """The technique ``name`` on ``renderer`` with ``options`` (defaults filled in); BadInput for an unknown
    technique, an option it does not take, or a required option missing."""
    if name not in TECHNIQUES:
        raise BadInput(f"technique {name!r}: expected one of {', '.join(TECHNIQUES)}")
    technique = TECHNIQUES[name]
    for option in options:
        if option not in technique.options:
            owners = owner_of(option)
            raise BadInput(f"option {option!r} does not apply to technique {name}"
                           + (f" (it is an option of {', '.join(owners)})" if owners else ""))
    missing = [o for o, default in technique.options.items() if default is REQUIRED and o not in options]
    if missing:
        raise BadInput(f"technique {name} needs {', '.join(missing)}")
    return technique.build(renderer, **{**{o: d for o, d in technique.options.items() if d is not REQUIRED},
                                        **options})
