"""Code that makes the service's derived files: plots (in the render process) and BVH in another layout
(in the thread pool), written to files.

The API process hands over file paths and plain data; the answer is the written file's path, or
the message of a user-facing error (a plot that cannot be made for this clip or report).
"""
from __future__ import annotations

import os
import secrets
import warnings
from pathlib import Path

from .library import (BvhLimits, Motion, load_clip, named, pipeline, plots, read_bvh, stored_analysis, user_errors,
                      write_bvh)


def _write(target: Path, data: bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_suffix(f".tmp-{secrets.token_hex(4)}")
    temporary.write_bytes(data)
    os.replace(temporary, target)


def _motion(spec: dict, limits: dict) -> Motion:
    """The clip a spec names: {"path", "name", "roles" (or None), "stances" (or None)}."""
    return load_clip(spec["path"], BvhLimits(**limits), spec["name"], spec.get("roles"), spec.get("stances"))


def _clip(spec: dict, limits: dict):
    """The clip's Analysis stored at upload ("analysis": its file) where it still fits the clip, else its Motion
    (the plot analyses it): a plot of a stored clip detects nothing again."""
    stored = None
    analysis = Path(spec["analysis"]) if spec.get("analysis") else None
    if analysis is not None and analysis.is_file():
        stored = stored_analysis(analysis.read_bytes(), spec.get("roles"), spec.get("stances"))
    return stored if stored is not None else _motion(spec, limits)


def _user_error_types() -> tuple[type[BaseException], ...]:
    return (*user_errors(), ValueError)


def render_clip_plot(clip: dict, kind: str, fmt: str, size: tuple[int, int], target: str,
                     limits: dict) -> str | None:
    """Plot `kind` of one clip (its analysis made here) into `target`; None, or why it cannot be made."""
    try:
        analysis = pipeline().analyse(_clip(clip, limits))
        data = plots().render_clip_plot(analysis.motion, analysis, kind, fmt, clip["name"], size=tuple(size))
    except _user_error_types() as error:
        return str(error)
    _write(Path(target), data)
    return None


def render_report_plot(report: dict, clips: dict[str, dict], kind: str, fmt: str, size: tuple[int, int],
                       target: str, limits: dict) -> str | None:
    """Plot `kind` of a job's report with its clips (input, source(s), output) into `target`."""
    try:
        given = {role: _clip(spec, limits) for role, spec in clips.items()}
        data = plots().render_report_plot(report, given, kind, fmt, size=tuple(size))
    except _user_error_types() as error:
        return str(error)
    _write(Path(target), data)
    return None


def convert_layout(source: str, name: str, layout: str, target: str, limits: dict) -> str | None:
    """Rewrite a BVH file in `layout` (see locomotion.bvh.LAYOUTS) into `target`."""
    try:
        motion = read_bvh(source, BvhLimits(**limits))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # joints that keep position channels are still right
            text = write_bvh(named(motion, name), layout=layout)
    except _user_error_types() as error:
        return str(error)
    _write(Path(target), text.encode("utf-8"))
    return None
