"""When the compiled kernels (``svgeom.kernels``) run instead of their numpy references.

Loading numba and each kernel from its on-disk cache costs a process ~0.5–1 s and ~90 MiB, which a small
one-shot bake never wins back; the references give identical results (``tests/test_kernels.py``). So each
step picks the kernel only for inputs of at least ``MIN_TRIANGLES`` triangles (vertices, objects: the
same count of elements), and numba is imported only then. Within ``for_scene``, a step of one object
counts as large as its whole scene: a small object beside a large one takes the kernels the large one
loads anyway (a floor welded by the reference next to a 1.3 M-triangle sphere imported scipy for it:
0.2 s). ``policy`` overrides the choice: ``"always"`` (the kernel tests hold every kernel to its
reference on small inputs too) or ``"never"``. A step that runs a kernel reaches the module through
``kernels()``, so that numba is imported only then.
"""

from contextlib import contextmanager
from contextvars import ContextVar

MIN_TRIANGLES = 50_000
policy = "auto"  # "auto" | "always" | "never"

#: ``svgeom.kernels`` once ``kernels()`` has imported it.
_kernels = None


def kernels():
    """The compiled kernels (``svgeom.kernels``), imported on the first call: importing them loads numba,
    so the steps that run one call this when they run it rather than importing the module at the top.
    After the first call it is a global read; a ``from .kernels import`` inside each step cost 2–3 µs a
    call, ~30 µs a light over a bake's dozen kernel calls."""
    global _kernels
    if _kernels is None:
        from . import kernels as module  # noqa: PLC0415  (numba loads here; another thread's import is waited for)

        _kernels = module
    return _kernels


#: The size of the scene whose parts are being handled (``for_scene``); 0 outside one.
_scene_size: ContextVar[int] = ContextVar("scene_size", default=0)


def wanted(size: int) -> bool:
    """Whether a step over ``size`` elements should run its compiled kernel."""
    if policy == "always":
        return True
    if policy == "never":
        return False
    return max(size, _scene_size.get()) >= MIN_TRIANGLES


@contextmanager
def for_scene(size: int):
    """Within: every step counts as at least ``size`` elements (a scene's triangles, while its objects are
    handled one by one)."""
    token = _scene_size.set(max(size, _scene_size.get()))
    try:
        yield
    finally:
        _scene_size.reset(token)


#: Input files of at least this many bytes in all hold well over ``MIN_TRIANGLES`` triangles in any format
#: svkit reads (an ASCII STL, the most verbose, takes ~250 bytes a triangle), so their scene will load the
#: kernels: ``intake.load_scene`` starts loading them before it reads such files (``prefetch``).
PREFETCH_BYTES = 16 * 2**20

_prefetching = []


def prefetch(warm) -> None:
    """Start loading numba and the kernels in a background thread, once per process: ``warm()`` runs
    there (it imports the kernels and calls the first ones on a tiny input, which loads them from the
    cache), while the caller reads its input files. Loading costs a process ~0.5–1 s (numba's import, its
    JIT's set-up, each kernel's cache) that reading a large file can partly hide: ``svkit bake`` of
    icosphere(8) + floor (a 25 MB PLY) took 1.50 -> 1.41 s (medians of ten runs each, taking turns).
    Nothing waits for the thread: a kernel called before it is done waits for numba's own compile lock.
    Not under ``policy = "never"``."""
    if policy == "never" or _prefetching:
        return
    import threading  # noqa: PLC0415  (only a large scene needs it)

    def quietly():
        try:
            warm()
        except Exception:  # noqa: BLE001  (whatever failed fails again, reported, where the bake needs it)
            pass

    _prefetching.append(threading.Thread(target=quietly, name="svkit-kernels", daemon=True))
    _prefetching[0].start()
