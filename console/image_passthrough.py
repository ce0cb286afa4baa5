"""JPEG pass-through into viser image panes: the camera's bytes reach the browser as they came.

``GuiImageHandle.image = ndarray`` decodes nothing but re-encodes every frame (measured at up to
2.5x the cost of handing the bytes over). viser 1.1 keeps an image pane's wire bytes and format
in two props of ``GuiImageProps``, ``_data`` and ``_format``; assigning them sends exactly those
bytes. That is viser-internal, so it lives here alone, checked at import (and by
``tests/test_console_app.py``), with viser's version range pinned in ``pyproject.toml``.
"""

from __future__ import annotations

import dataclasses

import viser
from viser._messages import GuiImageProps

_WIRE_FIELDS = {"_data", "_format"}


def check_viser_supports_passthrough() -> None:
    """Raise ``ImportError`` when this viser keeps image bytes differently than 1.1 does."""
    fields = {f.name for f in dataclasses.fields(GuiImageProps)}
    if not fields >= _WIRE_FIELDS:
        raise ImportError(
            f"viser {viser.__version__}: GuiImageProps has no {sorted(_WIRE_FIELDS - fields)}; "
            "console/image_passthrough.py needs updating for this viser (pyproject.toml pins the tested range)"
        )


def show_jpeg(handle: viser.GuiImageHandle, jpeg: bytes) -> None:
    """Show ``jpeg`` (the bytes of one JPEG file) in ``handle``'s pane, without re-encoding it."""
    handle._format = "jpeg"
    handle._data = jpeg


check_viser_supports_passthrough()
