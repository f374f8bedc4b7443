"""Errors with stable machine-readable codes.

Every failure a user can cause (a bad file, an image without a face, a trimap of the
wrong size...) is raised as a :class:`Struct2HairError` subclass carrying a short
``code``.  The CLI prints ``error[code]: message`` and exits with status 2; the service
maps the code to an HTTP status or a failed job's ``error.code``.
"""

from __future__ import annotations

__all__ = [
    "Struct2HairError",
    "InputError",
    "FormatError",
    "ImageError",
    "ImageTooLargeError",
    "NoFaceError",
    "NoHairError",
    "CameraError",
    "CHSError",
]


class Struct2HairError(Exception):
    """Base class of every error that is the caller's to fix.

    Parameters
    ----------
    message : str
        What was wrong, in words a user understands.
    code : str, optional
        Stable identifier (``snake_case``); defaults to the class's ``code``.
    details : dict, optional
        JSON-serialisable extra information (e.g. the faces found).
    """

    code = "invalid_input"

    def __init__(self, message: str, *, code: str | None = None, details: dict | None = None):
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code
        self.details = details or {}

    def to_dict(self) -> dict:
        out = {"code": self.code, "message": self.message}
        if self.details:
            out["details"] = self.details
        return out


class InputError(Struct2HairError, ValueError):
    """A parameter or option is out of range or malformed."""

    code = "invalid_input"


class FormatError(Struct2HairError, ValueError):
    """A hair, mesh or HSD file is malformed (truncated, bad counts, NaN...)."""

    code = "invalid_file"


class ImageError(Struct2HairError, ValueError):
    """An image or trimap cannot be decoded or does not fit the portrait."""

    code = "invalid_image"


class ImageTooLargeError(ImageError):
    """An image has more pixels than allowed (decompression bomb guard)."""

    code = "image_too_large"


class NoFaceError(Struct2HairError):
    """No face was found in the portrait (or the requested face does not exist)."""

    code = "no_face"


class NoHairError(Struct2HairError):
    """No hair region could be found or derived."""

    code = "no_hair"


class CameraError(Struct2HairError, ValueError):
    """A camera is malformed or cannot be estimated."""

    code = "invalid_camera"


class CHSError(Struct2HairError):
    """The critical hair shape database is missing, empty or malformed."""

    code = "invalid_chs"
