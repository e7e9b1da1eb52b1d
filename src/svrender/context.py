"""The headless EGL context and the render targets, and the one error for "no GL here".

A standalone EGL context needs no window or display server: Mesa's llvmpipe on a CPU machine, the vendor
driver on a GPU machine. One context is made per process and reused (creating contexts is slow and some
drivers leak them). Render targets for one image size share a single ``GL_DEPTH24_STENCIL8`` buffer, so the
colour pass, the stencil count and the float counter all see the same scene depth.
"""

from svgeom.errors import SvkitError

from . import rawgl

#: The system packages that provide headless EGL + a software GL driver on Debian/Ubuntu.
GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
#: GL 4.3 is needed for shader storage buffers (per-triangle multiplicities in the counter backend).
REQUIRED_GL = 430


class GLUnavailable(SvkitError):
    """No usable headless OpenGL: EGL or a GL driver is missing, or the GL version is too old."""


_CONTEXT = None


def get_context():
    """The process-wide moderngl EGL context (created on first use); raises GLUnavailable when impossible."""
    global _CONTEXT
    if _CONTEXT is not None:
        return _CONTEXT
    try:
        import moderngl  # noqa: PLC0415  (so that a broken install becomes GLUnavailable's one line)
    except ImportError as exc:  # pragma: no cover - moderngl is a hard dependency
        raise GLUnavailable(f"moderngl is not installed ({exc}); pip install moderngl") from None
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL)
    except Exception as exc:  # glcontext raises plain Exceptions naming the missing library
        raise GLUnavailable(
            f"cannot create a headless EGL OpenGL {REQUIRED_GL // 100}.{REQUIRED_GL % 100 // 10} context "
            f"({str(exc).strip() or type(exc).__name__}); install {GL_PACKAGES} "
            f"(apt-get install {GL_PACKAGES})") from None
    try:
        rawgl.gl().glGetString(rawgl.gl().GL_VERSION)
    except Exception as exc:
        ctx.release()
        raise GLUnavailable(f"PyOpenGL cannot reach the EGL context ({exc}); install {GL_PACKAGES} and "
                            "PyOpenGL, and set PYOPENGL_PLATFORM=egl before anything imports OpenGL") from None
    ctx.gc_mode = "auto"  # moderngl objects dropped by Python release their GL names
    _CONTEXT = ctx
    return ctx


_PARKING = {}


def parking_framebuffer(ctx):
    """A 1×1 framebuffer kept for the context's lifetime, bound before render targets are released."""
    if id(ctx) not in _PARKING:
        _PARKING[id(ctx)] = ctx.simple_framebuffer((1, 1))
    return _PARKING[id(ctx)]


def gl_info() -> dict:
    """Renderer, vendor and version strings of the context (for stats and benchmarks)."""
    ctx = get_context()
    return {key: ctx.info.get(key, "") for key in ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")}


class Targets:
    """Framebuffers for one image size: RGBA8 colour, an R32F counter and an R32F fill target; and
    ``scene``, the colour with an RGBA32F ``surface_tex`` beside it, which the snapped pipeline's depth pass
    fills for its deferred lit pass (``shaders.LIT_DEFERRED``), made on first use (16 bytes a pixel that
    the standard pipeline never needs).

    All share one ``GL_DEPTH24_STENCIL8`` renderbuffer (made with raw GL; moderngl's depth renderbuffer has
    no stencil). ``count`` and ``fill`` never write depth (their depth mask is off).
    """

    def __init__(self, ctx, width: int, height: int):
        self.ctx, self.width, self.height = ctx, int(width), int(height)
        size = (self.width, self.height)
        self.color_tex = ctx.texture(size, 4)
        self.count_tex = ctx.texture(size, 1, dtype="f4")
        self.fill_tex = ctx.texture(size, 1, dtype="f4")
        for tex in (self.count_tex, self.fill_tex):
            tex.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth_stencil = rawgl.create_depth_stencil(*size)
        self._placeholders = []
        self.color = self._framebuffer(self.color_tex)
        self._scene = None  # (framebuffer, surface texture), made by ``scene``
        self.count = self._framebuffer(self.count_tex)
        self.fill = self._framebuffer(self.fill_tex)
        self.count.depth_mask = False
        self.fill.depth_mask = False

    def _scene_target(self):
        """(framebuffer, surface texture), made on the first call."""
        if self._scene is None:
            surface = self.ctx.texture((self.width, self.height), 4, dtype="f4")
            surface.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._scene = self._framebuffer(self.color_tex, surface), surface
        return self._scene

    @property
    def scene(self):
        """The colour and the surface texture (``surface_tex``) over the shared depth-stencil."""
        return self._scene_target()[0]

    @property
    def surface_tex(self):
        """Per pixel, what the snapped depth pass kept (``shaders.AMBIENT``'s ``surface``)."""
        return self._scene_target()[1]

    def _framebuffer(self, *textures):
        # moderngl must believe the framebuffer has a depth attachment (so that clears and depth masks
        # behave); the placeholder is then replaced by the shared depth-stencil renderbuffer.
        placeholder = self.ctx.depth_renderbuffer((self.width, self.height))
        fbo = self.ctx.framebuffer(list(textures), placeholder)
        rawgl.attach_depth_stencil(fbo.glo, self.depth_stencil)
        self._placeholders.append(placeholder)
        return fbo

    def release(self) -> None:
        # moderngl re-binds "the current framebuffer" after creating others: never leave a dead one current.
        parking_framebuffer(self.ctx).use()
        for obj in (self.color, self.count, self.fill, self.color_tex, self.count_tex, self.fill_tex,
                    *(self._scene or ()), *self._placeholders):
            obj.release()
        rawgl.delete_renderbuffer(self.depth_stencil)
