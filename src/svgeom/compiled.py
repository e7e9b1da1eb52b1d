"""When the compiled kernels (``svgeom.kernels``) run instead of their numpy references.

Loading numba and each kernel from its on-disk cache costs a process ~0.5–1 s and ~90 MiB, which a small
one-shot bake never wins back; the references give identical results (``tests/test_kernels.py``). So each
step picks the kernel only for inputs of at least ``MIN_TRIANGLES`` triangles (vertices, objects: the
same count of elements), and numba is imported only then. ``policy`` overrides the choice: ``"always"``
(the kernel tests hold every kernel to its reference on small inputs too) or ``"never"``.
"""

MIN_TRIANGLES = 50_000
policy = "auto"  # "auto" | "always" | "never"


def wanted(size: int) -> bool:
    """Whether a step over ``size`` elements should run its compiled kernel."""
    if policy == "always":
        return True
    if policy == "never":
        return False
    return size >= MIN_TRIANGLES
