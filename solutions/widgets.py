"""Live previews for the notebooks: sliders that re-render a small image in place.

:func:`live_preview` wires ipywidgets controls to a render function. Every change of a
control re-renders, encodes the image as PNG and swaps the bytes of one ``ipywidgets.Image``,
so the picture updates in place instead of piling up outputs; a label under it says at what
size it was rendered and how long that took. The time of every update is kept in
``preview.times_ms`` (and its size in ``preview.sizes``), so a notebook can measure its own
latency by moving the sliders from code (:meth:`LivePreview.measure`).

Each preview has a frame budget (``budget_ms``). When a frame takes longer, the next ones are
rendered at a lower resolution (shown at the same size on screen) until they fit, and the
label says so; when frames are fast again the resolution goes back up. A render function may
return a :class:`HeatMap` (per-pixel counts, see :func:`heat_map`) instead of an image: it is
shown in colour with a colour bar beside it.
"""
from __future__ import annotations

import html
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

import ipywidgets as widgets

from . import image as _image

RenderFn = Callable[..., "NDArray | HeatMap"]

#: Fractions of the full width and height a preview may drop to when it is over budget.
SCALES = (1.0, 0.75, 0.5, 0.375, 0.25)
#: Share of the budget the kernel may spend (render + PNG); the rest is the trip to the browser
#: and back (measured there at about 50 ms on a quiet 2-core machine, more with another job
#: running, where the budgets must still hold: chapter 05 took 114 ms with half of 100 ms).
KERNEL_SHARE = 0.4
#: Frames within budget before a lowered resolution goes up one step again.
CALM_FRAMES = 3


def png_bytes(img: NDArray) -> bytes:
    """PNG bytes of an (H, W, 3) float [0, 1] or uint8 image."""
    return _image.encode_png(np.asarray(img))


@dataclass
class HeatMap:
    """Per-pixel values ``(H, W)`` to show as a heat map with a colour bar from 0 to ``vmax``."""
    values: NDArray
    label: str                 # what the values count, e.g. "nodes visited per pixel"
    vmax: float
    cmap: str = "viridis"
    note: str = ""             # added to the preview's label, e.g. the mean

    def lut(self, n: int = 256) -> NDArray:
        import matplotlib

        return matplotlib.colormaps[self.cmap](np.linspace(0, 1, n))[:, :3]

    def rgb(self) -> NDArray:
        """The values in colour, ``(H, W, 3)`` uint8; values above ``vmax`` get the top colour."""
        lut = (self.lut() * 255 + 0.5).astype(np.uint8)
        v = np.nan_to_num(np.asarray(self.values, dtype=np.float64), nan=0.0)
        idx = np.clip(v / max(float(self.vmax), 1e-12) * (len(lut) - 1) + 0.5, 0, len(lut) - 1).astype(np.intp)
        return lut[idx]

    def colorbar_html(self, height: int) -> str:
        """A vertical colour bar (CSS gradient) with ticks at 0, half and ``vmax``."""
        stops = ", ".join(f"rgb({r:.0f},{g:.0f},{b:.0f}) {100 * i / 8:.1f}%"
                          for i, (r, g, b) in enumerate(self.lut(9)[::-1] * 255))
        top, mid = f"{self.vmax:g}", f"{self.vmax / 2:g}"
        tick = "position:absolute;left:22px;font-size:11px;line-height:11px;"
        return (f'<div class="rt-colorbar" style="position:relative;height:{height}px;width:96px;margin-left:6px">'
                f'<div style="position:absolute;top:0;left:0;width:16px;height:{height}px;'
                f'background:linear-gradient({stops});border:1px solid #888"></div>'
                f'<span style="{tick}top:0">{top}+</span>'
                f'<span style="{tick}top:{height / 2 - 5:.0f}px">{mid}</span>'
                f'<span style="{tick}top:{height - 11}px">0</span>'
                f'<span style="position:absolute;left:52px;top:0;writing-mode:vertical-rl;font-size:11px">'
                f'{html.escape(self.label)}</span></div>')


def heat_map(values: NDArray, label: str, vmax: float | None = None, cmap: str = "viridis",
             note: str = "") -> HeatMap:
    """What a render function returns to show per-pixel ``values`` (counts, costs) in colour.
    ``vmax`` fixes the top of the colour bar (keep it fixed so that two settings compare);
    by default it is the largest value."""
    values = np.asarray(values)
    if vmax is None:
        vmax = float(np.max(values)) if values.size else 1.0
    return HeatMap(values, label, float(vmax) if vmax > 0 else 1.0, cmap, note)


class LivePreview(widgets.VBox):
    """Controls, the image (with a colour bar beside it for heat maps) and a status label.
    Built by :func:`live_preview`."""

    def __init__(self, render_fn: RenderFn, controls: dict[str, widgets.ValueWidget],
                 width: int = 320, height: int = 240, budget_ms: float = 100.0):
        self.render_fn = render_fn
        self.controls = dict(controls)
        self.width, self.height = int(width), int(height)
        self.budget_ms = float(budget_ms)
        self.scale = 1.0
        self.times_ms: list[float] = []
        self.sizes: list[tuple[int, int]] = []
        self._full_ms: float | None = None       # the last frame's time at full resolution
        self._calm = 0                            # frames within budget since the last one over (-1: one over)
        self._seen: dict[float, float] = {}       # scale -> the last frame's ms at that scale
        self.image = widgets.Image(format="png", width=self.width, height=self.height)
        self.colorbar = widgets.HTML()
        self.label = widgets.HTML()
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        super().__init__([*self.controls.values(), widgets.HBox([self.image, self.colorbar]), self.label])
        self.add_class("rt-preview")   # lets a browser test find the preview
        self.refresh()

    def values(self) -> dict:
        """The current value of every control, by name."""
        return {name: c.value for name, c in self.controls.items()}

    def size(self, scale: float | None = None) -> tuple[int, int]:
        """The render size at ``scale`` (default: the current one)."""
        s = self.scale if scale is None else scale
        return max(1, round(self.width * s)), max(1, round(self.height * s))

    def refresh(self) -> float:
        """Render with the current control values; returns the time in ms (render + PNG)."""
        w, h = self.size()
        t0 = time.perf_counter()
        try:
            out = self.render_fn(width=w, height=h, **self.values())
            note = ""
            if isinstance(out, HeatMap):
                img, note = out.rgb(), out.note
                self.colorbar.value = out.colorbar_html(self.height)
            else:
                img = out
                self.colorbar.value = ""
            self.image.value = png_bytes(img)
        except Exception as exc:  # show it under the picture instead of losing it in the log
            self.label.value = html.escape(f"render failed: {type(exc).__name__}: {exc}")
            raise
        ms = (time.perf_counter() - t0) * 1e3
        self.times_ms.append(ms)
        self.sizes.append((w, h))
        text = f"{w}x{h} rendered in {ms:.0f} ms"
        if self.scale < 1:
            why = (f"a {self.width}x{self.height} frame took {self._full_ms:.0f} ms"
                   if self._full_ms is not None else "frames were slow")
            text += (f" (resolution lowered to stay within this preview's {self.budget_ms:.0f} ms budget:"
                     f" {why})")
        if ms > KERNEL_SHARE * self.budget_ms and self.scale < 1:
            text += "; still over budget: a busy or slow machine"
        self.label.value = ('<div class="rt-status" style="line-height:1.3;font-size:12px;max-width:640px">'
                            f'{html.escape(text + (f"; {note}" if note else ""))}</div>')
        self._adapt(ms)
        return ms

    def predict(self, scale: float) -> float:
        """Predicted ms of a frame at ``scale``, from the last frame at each scale seen: a
        fixed cost plus a cost per pixel, fitted when two scales are known (a per-pixel cost
        alone from one)."""
        pts = sorted(self._seen.items())
        if len(pts) < 2:
            s0, ms0 = pts[-1]
            return ms0 * (scale / s0) ** 2
        px = np.array([s * s for s, _ in pts])
        ms = np.array([m for _, m in pts])
        per_px, fixed = np.polyfit(px, ms, 1)
        per_px, fixed = max(per_px, 0.0), max(fixed, 0.0)
        return fixed + per_px * scale * scale

    def _adapt(self, ms: float) -> None:
        """Pick the scale of the next frame. Over the kernel's share of the budget twice in a
        row (or once by half as much again): the largest scale predicted to fit; within it for
        a few frames: one step up, if that is predicted to fit. If none fits, the
        largest that is not much slower than the smallest: with a big fixed cost per frame,
        fewer pixels would not help."""
        if self.scale == 1.0:
            self._full_ms = ms
        self._seen[self.scale] = ms
        limit = KERNEL_SHARE * self.budget_ms
        i = SCALES.index(self.scale)
        over = ms > limit and (self._calm < 0 or ms > 1.5 * limit)   # twice in a row, or far over
        if ms > limit and not over:
            self._calm = -1                      # one slow frame (a hiccup?): wait for the next
        elif over:
            self._calm = 0
            fits = [s for s in SCALES[i + 1:] if self.predict(s) <= limit]
            if fits:
                self.scale = fits[0]
            else:
                floor = self.predict(SCALES[-1])
                self.scale = next(s for s in SCALES[i:] if self.predict(s) <= 1.25 * floor)
        else:
            self._calm = max(self._calm, 0) + 1
            if self._calm % (3 * CALM_FRAMES) == 0:      # long calm: forget old frames of other sizes
                self._seen = {self.scale: ms}
            if i > 0 and self._calm >= CALM_FRAMES and self.predict(SCALES[i - 1]) <= 0.9 * limit:
                self.scale = SCALES[i - 1]
                self._calm = 0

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

    def report(self, times_ms: list[float] | None = None) -> str:
        """``median T ms (spread LO-HI) over N updates at WxH``, of ``times_ms`` (default: all)."""
        t = self.times_ms if times_ms is None else times_ms
        sizes = self.sizes[-len(t):] if t else []
        where = ", ".join(f"{w}x{h}" for w, h in dict.fromkeys(sizes))
        return (f"median {np.median(t):.0f} ms (spread {min(t):.0f}-{max(t):.0f}) over {len(t)} updates"
                f" at {where}") if t else "no updates"


def live_preview(render_fn: RenderFn, controls: dict[str, widgets.ValueWidget],
                 width: int = 320, height: int = 240, budget_ms: float = 100.0) -> LivePreview:
    """A widget that calls ``render_fn(width=..., height=..., **{name: control.value})``
    whenever a control changes and shows the returned (H, W, 3) image (float in [0, 1] or
    uint8), or a :class:`HeatMap`, with its render time. When a frame takes longer than the
    kernel's share of ``budget_ms``, the next ones are rendered smaller (and shown at the same
    size) until they fit. Display it as the last expression of a cell."""
    return LivePreview(render_fn, controls, width, height, budget_ms)
