"""The look shared by every plot: role and foot colours, figures sized in pixels, PNG and SVG bytes.

Figures are plain `matplotlib.figure.Figure` objects drawn by the Agg and SVG canvases: pyplot (and
its global figure registry) is never used, so plots can be made from any thread.
"""
from __future__ import annotations

import io
import textwrap
import threading

import matplotlib
from matplotlib.figure import Figure

from locomotion.errors import PlotError

FORMATS = ("png", "svg")
DPI = 100
DEFAULT_SIZE = (1000, 600)
MIN_SIDE, MAX_SIDE = 200, 4000

# The same colour for a clip's role in every plot.
ROLE_COLOURS = {"input": "#1f77b4", "source": "#ff7f0e", "output": "#2ca02c"}
SOURCE_STYLES = ("-", "--", ":", "-.")          # several timing sources: one line style each
FOOT_COLOURS = {"left": "#6a3d9a", "right": "#a6611a"}
# Foot phases inside a stance: foot strike, foot flat, push off.
PHASE_SHADES = {"FS": "#bdbdbd", "FF": "#737373", "PO": "#252525"}
PHASE_NAMES = {"FS": "foot strike (SS to FF)", "FF": "foot flat (FF to HO)", "PO": "push off (HO to ES)"}
# Key times: marker and colour.
KEY_MARKS = {"SS": ("v", "#d62728"), "MS": ("D", "#f0c000"), "ES": ("^", "#17becf")}
CYCLE_COLOUR = "#1f77b4"
SEGMENT_PALETTE = ("#8dd3c7", "#fb8072", "#80b1d3", "#fdb462", "#b3de69", "#fccde5", "#bebada", "#ffed6f",
                   "#bc80bd", "#ccebc5")

_SAVE_LOCK = threading.Lock()   # rc_context below changes matplotlib's process-wide settings while saving


def check_format(fmt: str) -> str:
    fmt = str(fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise PlotError(f"unknown plot format {fmt!r}; use one of {', '.join(FORMATS)}")
    return fmt


def new_figure(size: tuple[int, int] = DEFAULT_SIZE, layout: str | None = "constrained") -> Figure:
    """A blank figure of `size` (width, height) pixels; constrained layout unless `layout` is None
    (then place the axes with `pixel_margins`: constrained layout doubles the time to save a plot)."""
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise PlotError(f"plot size must be (width, height) in pixels, got {size!r}") from None
    if not (MIN_SIDE <= width <= MAX_SIDE and MIN_SIDE <= height <= MAX_SIDE):
        raise PlotError(f"plot size {width}x{height} px is outside {MIN_SIDE}..{MAX_SIDE} px a side")
    return Figure(figsize=(width / DPI, height / DPI), dpi=DPI, layout=layout)


def pixel_margins(figure: Figure, left: float = 80, right: float = 20, top: float = 40, bottom: float = 55,
                  between: float = 0.0) -> None:
    """Axes placed with fixed margins in pixels (the same look at any figure size); `between` is the
    gap between stacked axes, in pixels."""
    width, height = figure.get_figwidth() * DPI, figure.get_figheight() * DPI
    figure.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height,
                           bottom=bottom / height, hspace=between / max(height - top - bottom, 1.0) * 2)


def to_bytes(figure: Figure, fmt: str) -> bytes:
    """The figure as PNG or SVG bytes; SVG keeps text as text (searchable) and carries no date, so the
    same plot gives the same bytes."""
    fmt = check_format(fmt)
    buffer = io.BytesIO()
    metadata = {"Date": None} if fmt == "svg" else {"Software": None}
    with _SAVE_LOCK, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "locomotion"}):
        figure.savefig(buffer, format=fmt, dpi=DPI, metadata=metadata)
    return buffer.getvalue()


def fit_title(text: str, width_px: float, font_px: float = 9.5) -> str:
    """A title wrapped to lines that fit `width_px` pixels."""
    return textwrap.fill(text, max(int(width_px / font_px), 20))


def seconds_axis(axes, label: str = "time (s)") -> None:
    axes.set_xlabel(label)
    axes.grid(True, axis="x", color="#e0e0e0", linewidth=0.6)
    axes.set_axisbelow(True)


def role_label(role: str, name: str) -> str:
    return f"{role} {name}" if name else role
