"""The one small hierarchy of svkit errors.

Every failure a user can cause is one of these, so the CLI can map it to a single line naming the file and
the problem, and exit code 2, without a traceback.
"""


class SvkitError(Exception):
    """Base class: a problem the user can act on (bad input, bad file, missing system library)."""


class BadInput(SvkitError):
    """A mesh, scene or parameter that cannot be baked (unreadable, empty, NaN/Inf, changed since baking)."""


class BadFile(SvkitError):
    """A .svb bake file that is of the wrong version, corrupt or truncated."""


class CertificateError(SvkitError):
    """A bake whose output is not a closed integer-weighted surface; never written to disk."""


class WorkerLost(SvkitError):
    """A worker process of a parallel bake died (killed, or out of memory); nothing was written."""
