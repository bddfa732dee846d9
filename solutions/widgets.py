"""Live previews for the notebooks: sliders that re-render a small image in place.

:func:`live_preview` wires ipywidgets controls to a render function. Every change of a
control re-renders, encodes the image as PNG and swaps the bytes of one ``ipywidgets.Image``,
so the picture updates in place instead of piling up outputs; a label shows how long the
render took. The time of every update is kept in ``preview.times_ms``, so a notebook can
measure its own latency by moving the sliders from code (:meth:`LivePreview.measure`).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np
from numpy.typing import NDArray

import ipywidgets as widgets

from . import image as _image

RenderFn = Callable[..., NDArray]


def png_bytes(img: NDArray) -> bytes:
    """PNG bytes of an (H, W, 3) float [0, 1] or uint8 image."""
    return _image.encode_png(np.asarray(img))


class LivePreview(widgets.VBox):
    """Controls, the image and a timing label. Built by :func:`live_preview`."""

    def __init__(self, render_fn: RenderFn, controls: dict[str, widgets.ValueWidget],
                 width: int = 320, height: int = 240):
        self.render_fn = render_fn
        self.controls = dict(controls)
        self.width, self.height = int(width), int(height)
        self.times_ms: list[float] = []
        self.image = widgets.Image(format="png", width=self.width, height=self.height)
        self.label = widgets.Label()
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        super().__init__([*self.controls.values(), self.image, self.label])
        self.add_class("rt-preview")   # lets a browser test find the preview
        self.refresh()

    def values(self) -> dict:
        """The current value of every control, by name."""
        return {name: c.value for name, c in self.controls.items()}

    def refresh(self) -> float:
        """Render with the current control values; returns the time in ms (render + PNG)."""
        t0 = time.perf_counter()
        try:
            img = self.render_fn(width=self.width, height=self.height, **self.values())
            self.image.value = png_bytes(img)
        except Exception as exc:  # show it under the picture instead of losing it in the log
            self.label.value = f"render failed: {type(exc).__name__}: {exc}"
            raise
        ms = (time.perf_counter() - t0) * 1e3
        self.times_ms.append(ms)
        self.label.value = f"{self.width}x{self.height} rendered in {ms:.0f} ms"
        return ms

    def _on_change(self, change) -> None:
        self.refresh()

    def measure(self, name: str, values) -> list[float]:
        """Set control ``name`` to each of ``values`` in turn (as a user dragging the slider
        would) and return the time of every re-render in ms."""
        start = len(self.times_ms)
        control = self.controls[name]
        for v in values:
            if control.value == v:
                self.refresh()
            else:
                control.value = v
        return self.times_ms[start:]


def live_preview(render_fn: RenderFn, controls: dict[str, widgets.ValueWidget],
                 width: int = 320, height: int = 240) -> LivePreview:
    """A widget that calls ``render_fn(width=..., height=..., **{name: control.value})``
    whenever a control changes and shows the returned (H, W, 3) image (float in [0, 1] or
    uint8) with its render time. Display it as the last expression of a cell."""
    return LivePreview(render_fn, controls, width, height)
