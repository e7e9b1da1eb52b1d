"""The few raw OpenGL calls moderngl does not offer, and the only module that makes raw GL calls.

moderngl has no stencil API and its depth renderbuffers are depth-only, so the stencil shadow-volume passes
need, on moderngl's own current context: a ``GL_DEPTH24_STENCIL8`` renderbuffer attached to a moderngl
framebuffer, ``glStencilFuncSeparate``/``glStencilOpSeparate``, the stencil clear and read-back,
``GL_DEPTH_CLAMP``, ``GL_CLIP_DISTANCE0`` and ``glFrontFace``. PyOpenGL resolves these through EGL
(``PYOPENGL_PLATFORM=egl``, set here before OpenGL is first imported) and issues them on whatever context is
current, which is the EGL context moderngl made current. Keeping them in one place keeps the state the rest of
the renderer cannot see through moderngl small and auditable: every setter here is paired with a reset in
``reset_state``."""

import os

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

_GL = None


def gl():
    """The PyOpenGL ``OpenGL.GL`` module, imported lazily (so importing svrender never needs libGL)."""
    global _GL
    if _GL is None:
        from OpenGL import GL  # noqa: PLC0415  (deliberately lazy)

        _GL = GL
    return _GL


# Symbolic names used by the passes, so that callers never touch GL enums directly.
def enums():
    GL = gl()
    return {
        "always": GL.GL_ALWAYS, "equal": GL.GL_EQUAL, "keep": GL.GL_KEEP,
        "incr_wrap": GL.GL_INCR_WRAP, "decr_wrap": GL.GL_DECR_WRAP,
        "front": GL.GL_FRONT, "back": GL.GL_BACK, "front_and_back": GL.GL_FRONT_AND_BACK,
    }


def create_depth_stencil(width: int, height: int) -> int:
    """A new ``GL_DEPTH24_STENCIL8`` renderbuffer of the given size; returns its GL name."""
    GL = gl()
    name = int(GL.glGenRenderbuffers(1))
    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, name)
    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH24_STENCIL8, int(width), int(height))
    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, 0)
    return name


def attach_depth_stencil(framebuffer_glo: int, renderbuffer: int) -> None:
    """Attach ``renderbuffer`` as the depth *and* stencil attachment of a (moderngl) framebuffer object.

    Raises RuntimeError if the framebuffer is then incomplete. The previously bound framebuffer is restored.
    """
    GL = gl()
    previous = int(GL.glGetIntegerv(GL.GL_FRAMEBUFFER_BINDING))
    GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, int(framebuffer_glo))
    try:
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT, GL.GL_RENDERBUFFER,
                                     int(renderbuffer))
        status = int(GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER))
    finally:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, previous)
    if status != GL.GL_FRAMEBUFFER_COMPLETE:
        raise RuntimeError(f"depth-stencil framebuffer incomplete (status 0x{status:x})")


def delete_renderbuffer(renderbuffer: int) -> None:
    gl().glDeleteRenderbuffers(1, [int(renderbuffer)])


def stencil_test(enabled: bool) -> None:
    GL = gl()
    (GL.glEnable if enabled else GL.glDisable)(GL.GL_STENCIL_TEST)


def stencil_func(func: str, ref: int = 0, mask: int = 0xFF) -> None:
    """The same stencil test for both faces (``func`` is ``'always'`` or ``'equal'``)."""
    GL = gl()
    GL.glStencilFuncSeparate(GL.GL_FRONT_AND_BACK, enums()[func], int(ref), int(mask))


def stencil_op(face: str, stencil_fail: str, depth_fail: str, depth_pass: str) -> None:
    """``glStencilOpSeparate`` for ``'front'``, ``'back'`` or ``'front_and_back'`` faces."""
    e = enums()
    gl().glStencilOpSeparate(e[face], e[stencil_fail], e[depth_fail], e[depth_pass])


def stencil_write_mask(mask: int) -> None:
    gl().glStencilMask(int(mask))


def clear_stencil(value: int) -> None:
    """Clear the bound framebuffer's stencil to ``value`` mod 256 (all eight bits writable)."""
    GL = gl()
    GL.glStencilMask(0xFF)
    GL.glClearStencil(int(value) % 256)
    GL.glClear(GL.GL_STENCIL_BUFFER_BIT)


def depth_clamp(enabled: bool) -> None:
    """``GL_DEPTH_CLAMP``: no near/far clipping, depth clamped to [0, 1] (points at infinity survive)."""
    GL = gl()
    (GL.glEnable if enabled else GL.glDisable)(GL.GL_DEPTH_CLAMP)


def near_slab_clip(enabled: bool) -> None:
    """``GL_CLIP_DISTANCE0``: keep only what the vertex shader's ``u_clip`` plane says is in front of it."""
    GL = gl()
    (GL.glEnable if enabled else GL.glDisable)(GL.GL_CLIP_DISTANCE0)


def front_face_clockwise(clockwise: bool) -> None:
    """``glFrontFace``: CW makes the rasteriser call clockwise triangles front-facing (a winding flip)."""
    GL = gl()
    GL.glFrontFace(GL.GL_CW if clockwise else GL.GL_CCW)


def flush() -> None:
    """glFlush: hand what has been submitted to the rasteriser without waiting for it."""
    gl().glFlush()


def read_stencil(width: int, height: int) -> np.ndarray:
    """(height, width) uint8 stencil of the bound framebuffer, GL row order (row 0 at the *bottom*)."""
    GL = gl()
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    data = GL.glReadPixels(0, 0, int(width), int(height), GL.GL_STENCIL_INDEX, GL.GL_UNSIGNED_BYTE)
    return np.frombuffer(data, np.uint8).reshape(height, width).copy()


def read_depth(width: int, height: int) -> np.ndarray:
    """(height, width) float32 window depth of the bound framebuffer, GL row order (row 0 at the bottom)."""
    GL = gl()
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    data = GL.glReadPixels(0, 0, int(width), int(height), GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
    return np.frombuffer(data, np.float32).reshape(height, width).copy()


def reset_state() -> None:
    """Back to GL defaults for everything this module sets, so moderngl's view of the state is true again."""
    GL = gl()
    GL.glDisable(GL.GL_STENCIL_TEST)
    GL.glStencilFuncSeparate(GL.GL_FRONT_AND_BACK, GL.GL_ALWAYS, 0, 0xFF)
    GL.glStencilOpSeparate(GL.GL_FRONT_AND_BACK, GL.GL_KEEP, GL.GL_KEEP, GL.GL_KEEP)
    GL.glStencilMask(0xFF)
    GL.glDisable(GL.GL_DEPTH_CLAMP)
    GL.glDisable(GL.GL_CLIP_DISTANCE0)
    GL.glFrontFace(GL.GL_CCW)
