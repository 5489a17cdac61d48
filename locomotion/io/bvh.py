"""Reading and writing BVH in every common dialect.

The hierarchy is parsed iteratively (no recursion limit); the MOTION block is parsed
in chunks of whole lines by numpy and checked line by line only with array operations,
so memory stays near the size of the file plus the frame matrix.
"""
from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locomotion.core.skeleton import ALL_CHANNELS, POSITION_CHANNELS, ROTATION_CHANNELS, Motion, Skeleton
from locomotion.errors import BvhError


@dataclass(frozen=True)
class BvhLimits:
    """Guards against files that would exhaust memory or time.

    The frame time bounds keep every time window of the analysis (sized in seconds, so in
    frames it is seconds x fps) a bounded number of frames: with the frame count bounded by
    the bytes of the motion section, the work of a clip follows its size.
    """

    max_joints: int = 1000
    max_depth: int = 256
    max_frames: int = 1_000_000
    max_bytes: int = 256 * 1024 * 1024
    min_frame_time: float = 1e-4   # seconds (10 kHz)
    max_frame_time: float = 10.0   # seconds


DEFAULT_LIMITS = BvhLimits()
_CHANNEL_LOOKUP = {c.lower(): c for c in ALL_CHANNELS}


def _load_bytes(source: str | bytes | os.PathLike, limits: BvhLimits) -> tuple[bytes, str]:
    """Return the raw file bytes and a label for messages."""
    if isinstance(source, bytes):
        data, label = source, ""
    elif isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source
                                            and len(source) < 4096 and not source.lstrip().startswith("HIERARCHY")):
        path = Path(source)
        if not path.is_file():
            raise BvhError(f"no such file: {path}")
        size = path.stat().st_size
        if size > limits.max_bytes:
            raise BvhError(f"file is {size} bytes, over the limit of {limits.max_bytes}", source=str(path))
        data, label = path.read_bytes(), str(path)
    else:
        data, label = source.encode("utf-8"), ""
    if len(data) > limits.max_bytes:
        raise BvhError(f"file is {len(data)} bytes, over the limit of {limits.max_bytes}", source=label)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\n" not in data and b"\r" in data:
        data = data.replace(b"\r", b"\n")  # classic Mac line ends
    return data, label


_HEADER_TOKEN = re.compile(r"[{}]|[^\s{}]+|\n")


def _tokens_with_lines(text: str):
    """Yield (token, line) over the header, with braces split off as their own tokens.

    Lazily, one match at a time: a header of millions of tokens costs no more memory than its
    text (the parser stops at the first token that cannot come next)."""
    # Count "\n" only, so line numbers agree with the byte offsets used for the MOTION block.
    number = 1
    for match in _HEADER_TOKEN.finditer(text):
        token = match.group()
        if token == "\n":
            number += 1
        else:
            yield token, number


def _number(token: str, line: int, what: str, label: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise BvhError(f"expected a number for {what}, got {token!r}", line, label) from None
    if not np.isfinite(value):
        raise BvhError(f"{what} is not a finite number ({token})", line, label)
    return value


def _parse_hierarchy(text: str, label: str, limits: BvhLimits) -> Skeleton:
    motion_line = text.count("\n") + 1
    tokens = _tokens_with_lines(text)
    first = next(tokens, None)
    if first is None or first[0].upper() != "HIERARCHY":
        raise BvhError("missing HIERARCHY at the start of the file", first[1] if first else 1, label)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: list[tuple[int, np.ndarray]] = []
    # Stack entries: joint index, or -2 for an End Site block; opened_on: the line of each '{'.
    stack: list[int] = []
    opened_on: list[int] = []
    pending: tuple[str, int, int] | None = None  # (kind, joint index, line) awaiting '{'
    seen: set[str] = set()
    roots = 0
    last_line = first[1]

    def take(what: str) -> tuple[str, int]:
        nonlocal last_line
        token = next(tokens, None)
        if token is None:
            raise BvhError(f"file ends inside the hierarchy while reading {what}", last_line, label)
        last_line = token[1]
        return token

    for token, line in tokens:
        last_line = line
        keyword = token.upper()
        if keyword in ("ROOT", "JOINT"):
            if pending is not None:
                raise BvhError(f"expected '{{' after {pending[0]}, got {token!r}", line, label)
            if keyword == "ROOT":
                if stack:
                    raise BvhError("ROOT inside another joint", line, label)
                roots += 1
            elif not stack:
                raise BvhError("JOINT outside any ROOT (unbalanced braces?)", line, label)
            elif stack[-1] == -2:
                raise BvhError("JOINT inside an End Site", line, label)
            name, name_line = take("a joint name")
            if name in ("{", "}"):
                raise BvhError(f"{keyword} without a name", name_line, label)
            if name in seen:
                raise BvhError(f"duplicate joint name {name!r}", name_line, label)
            if len(names) >= limits.max_joints:
                raise BvhError(f"more than {limits.max_joints} joints (limit)", line, label)
            seen.add(name)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = (f"{keyword} {name}", len(names) - 1, line)
        elif keyword == "END":
            if not stack or stack[-1] == -2:
                raise BvhError("End Site outside a joint", line, label)
            site, site_line = take("'Site'")
            if site.upper() != "SITE":
                raise BvhError(f"expected 'Site' after End, got {site!r}", site_line, label)
            if len(end_sites) >= limits.max_joints:
                raise BvhError(f"more than {limits.max_joints} End Sites (limit)", line, label)
            end_sites.append((stack[-1], np.zeros(3)))
            pending = ("End Site", -2, line)
        elif token == "{":
            if pending is None:
                raise BvhError("'{' without a joint before it", line, label)
            stack.append(pending[1])
            opened_on.append(pending[2])
            if len(stack) > limits.max_depth:
                raise BvhError(f"hierarchy nested deeper than {limits.max_depth} (limit)", line, label)
            pending = None
        elif token == "}":
            if pending is not None:
                raise BvhError(f"expected '{{' after {pending[0]}", line, label)
            if not stack:
                raise BvhError("unbalanced braces: '}' with no open block", line, label)
            stack.pop()
            opened_on.pop()
        elif keyword == "OFFSET":
            if not stack:
                raise BvhError("OFFSET outside a joint", line, label)
            values = [_number(take("OFFSET values")[0], line, "OFFSET", label) for _ in range(3)]
            if stack[-1] == -2:
                end_sites[-1] = (end_sites[-1][0], np.array(values))
            else:
                offsets[stack[-1]] = values
        elif keyword == "CHANNELS":
            if not stack or stack[-1] == -2:
                raise BvhError("CHANNELS outside a joint", line, label)
            count_token, count_line = take("the channel count")
            try:
                count = int(count_token)
            except ValueError:
                raise BvhError(f"channel count must be an integer, got {count_token!r}", count_line, label) from None
            if not 0 <= count <= 6:
                raise BvhError(f"channel count must be 0 to 6, got {count}", count_line, label)
            joint_channels = []
            for _ in range(count):
                channel, channel_line = take("channel names")
                canonical = _CHANNEL_LOOKUP.get(channel.lower())
                if canonical is None:
                    raise BvhError(f"unknown channel {channel!r} on joint {names[stack[-1]]!r}", channel_line, label)
                if canonical in joint_channels:
                    raise BvhError(f"channel {canonical} listed twice on joint {names[stack[-1]]!r}", channel_line, label)
                joint_channels.append(canonical)
            channels[stack[-1]] = tuple(joint_channels)
        else:
            raise BvhError(f"unexpected {token!r} in the hierarchy", line, label)
    if pending is not None:
        raise BvhError(f"file ends before the '{{' of {pending[0]}", pending[2], label)
    if stack:
        innermost = "End Site" if stack[-1] == -2 else f"joint {names[stack[-1]]!r}"
        raise BvhError(f"unbalanced braces: {len(stack)} block(s) not closed before MOTION; the block of "
                       f"{innermost} (line {opened_on[-1]}) has no closing '}}'",
                       motion_line, label)
    if roots == 0:
        raise BvhError("the hierarchy has no ROOT joint", first[1], label)
    return Skeleton(tuple(names), np.array(parents), np.array(offsets), tuple(channels), tuple(end_sites))


def _find_motion(data: bytes, label: str) -> int:
    """Byte offset of the MOTION keyword, the first word on its line."""
    position = 0
    while True:
        position = data.find(b"MOTION", position)
        if position < 0:
            lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
            raise BvhError("missing MOTION section after the hierarchy", max(lines, 1), label)
        line_start = data.rfind(b"\n", 0, position) + 1
        after = data[position + 6:position + 7]
        if not data[line_start:position].strip() and after in (b"", b"\n", b"\r", b" ", b"\t"):
            return position
        position += 6


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def _header_field(data: bytes, start: int, key: bytes, label: str) -> tuple[str, int, int]:
    """Read the value after `key` on the next non-blank line: (value, next offset, line)."""
    while start < len(data) and data[start:start + 1] in b" \t\r\n":
        start += 1
    end = data.find(b"\n", start)
    end = len(data) if end < 0 else end
    line_text = data[start:end].decode("utf-8", "replace").strip()
    line_number = _line_of(data, start)
    head, sep, value = line_text.partition(":")
    if not sep or "".join(head.split()).lower() != key.decode().replace(" ", "").lower():
        raise BvhError(f"expected '{key.decode()}:' line, got {line_text[:60]!r}", line_number, label)
    return value.strip(), end + 1 if end < len(data) else end, line_number


_CHUNK_BYTES = 1 << 18


def _count_tokens(raw: np.ndarray) -> np.ndarray:
    """Tokens on each line of a uint8 block that starts at a line start (whitespace: any byte <= 32)."""
    space = raw <= 32
    starts = np.empty(raw.size, dtype=bool)
    starts[0] = not space[0]
    np.greater(space[:-1], space[1:], out=starts[1:])
    token_starts = np.flatnonzero(starts)
    del space, starts
    bounds = np.flatnonzero(raw == 10)
    bounds += 1
    bounds = np.concatenate([[0], bounds] if bounds.size and bounds[-1] == raw.size else [[0], bounds, [raw.size]])
    return np.diff(np.searchsorted(token_starts, bounds))


def _first_bad_token(chunk: bytes) -> tuple[int, str]:
    """Line index (within the chunk) and text of the first token numpy cannot read as a number."""
    for index, line in enumerate(chunk.split(b"\n")):
        for token in line.split():
            try:
                parsed = np.fromstring(token, dtype=np.float64, sep=" ")
            except ValueError:
                parsed = None
            if parsed is None or parsed.size != 1 or min(token) < 32:
                return index, token.decode("utf-8", "replace")[:40]
    return 0, chunk.split(b"\n", 1)[0].decode("utf-8", "replace")[:40]


def _parse_frames(data: bytes, start: int, expected_frames: int, width: int, label: str,
                  first_line: int) -> np.ndarray:
    """Parse the frame lines in chunks of whole lines: numpy reads the numbers, array
    operations check each line's value count, and memory stays near the output size."""
    # More values than bytes/2 cannot fit in the text: then 'Frames:' is wrong and we only count.
    plausible = expected_frames * width <= (len(data) - start) // 2 + 1
    out = np.empty(expected_frames * width if plausible else 0)
    frames_seen = 0
    lines_before = 0
    position = start
    last_frame_line = 0
    first_extra_line = None  # the line of frame expected_frames + 1, if the data has one
    while position < len(data):
        limit = position + _CHUNK_BYTES
        if limit >= len(data):
            end = len(data)
        else:
            end = data.rfind(b"\n", position, limit)
            if end < 0:
                end = data.find(b"\n", limit)
            end = len(data) if end < 0 else end + 1
        chunk = data[position:end]
        counts = _count_tokens(np.frombuffer(chunk, dtype=np.uint8))
        frame_lines = np.flatnonzero(counts)
        wrong = frame_lines[counts[frame_lines] != width]
        if wrong.size:
            line_index = int(wrong[0])
            frame = frames_seen + int(np.searchsorted(frame_lines, line_index)) + 1
            raise BvhError(f"frame {frame} has {int(counts[line_index])} values, expected {width} "
                           f"(one per channel)", first_line + lines_before + line_index, label)
        if plausible and frames_seen + frame_lines.size <= expected_frames and frame_lines.size and width:
            try:
                values = np.fromstring(chunk, dtype=np.float64, sep=" ")
            except ValueError:
                values = None
            if values is None or values.size != frame_lines.size * width:
                line_index, token = _first_bad_token(chunk)
                frame = frames_seen + int(np.searchsorted(frame_lines, line_index)) + 1
                raise BvhError(f"frame {frame}: {token!r} is not a number",
                               first_line + lines_before + line_index, label)
            finite = np.isfinite(values)
            if not finite.all():
                bad = int(np.argmin(finite))
                frame_in_chunk, column = divmod(bad, width)
                raise BvhError(f"frame {frames_seen + frame_in_chunk + 1}, channel {column + 1}: "
                               f"value {values[bad]} is not finite",
                               first_line + lines_before + int(frame_lines[frame_in_chunk]), label)
            out[frames_seen * width:(frames_seen + frame_lines.size) * width] = values
        if frame_lines.size:
            last_frame_line = lines_before + int(frame_lines[-1])
            if first_extra_line is None and frames_seen + frame_lines.size > expected_frames:
                first_extra_line = lines_before + int(frame_lines[expected_frames - frames_seen])
        frames_seen += int(frame_lines.size)
        lines_before += int(counts.size)
        position = end
    if width == 0:
        return np.zeros((expected_frames, 0))
    if frames_seen != expected_frames:
        where = first_extra_line if frames_seen > expected_frames else last_frame_line
        raise BvhError(f"'Frames: {expected_frames}' but the file has {frames_seen} frame lines",
                       first_line + where, label)
    return out.reshape(expected_frames, width)


def read_bvh(source: str | bytes | os.PathLike, limits: BvhLimits = DEFAULT_LIMITS) -> Motion:
    """Parse a BVH file (a path, or the text itself) into a Motion; raises BvhError."""
    data, label = _load_bytes(source, limits)
    motion_at = _find_motion(data, label)
    try:
        header = data[:motion_at].decode("utf-8")
    except UnicodeDecodeError as error:
        raise BvhError(f"hierarchy is not valid UTF-8 text ({error.reason})",
                       _line_of(data, error.start), label) from None
    skeleton = _parse_hierarchy(header, label, limits)
    cursor = motion_at + len(b"MOTION")
    frames_text, cursor, frames_line = _header_field(data, cursor, b"Frames", label)
    try:
        frame_count = int(frames_text)
    except ValueError:
        raise BvhError(f"'Frames:' must be a whole number, got {frames_text!r}", frames_line, label) from None
    if frame_count < 0:
        raise BvhError(f"'Frames:' must not be negative, got {frame_count}", frames_line, label)
    if frame_count > limits.max_frames:
        raise BvhError(f"{frame_count} frames, over the limit of {limits.max_frames}", frames_line, label)
    time_text, cursor, time_line = _header_field(data, cursor, b"Frame Time", label)
    frame_time = _number(time_text, time_line, "Frame Time", label)
    if frame_time <= 0:
        raise BvhError(f"'Frame Time' must be positive, got {time_text}", time_line, label)
    if not limits.min_frame_time <= frame_time <= limits.max_frame_time:
        raise BvhError(f"'Frame Time' {time_text} s is outside {limits.min_frame_time:g} to "
                       f"{limits.max_frame_time:g} s ({1 / limits.max_frame_time:g} to "
                       f"{1 / limits.min_frame_time:g} fps)", time_line, label)
    values = _parse_frames(data, cursor, frame_count, skeleton.channel_count, label, _line_of(data, cursor))
    name = Path(label).stem if label else ""
    return Motion(skeleton, frame_time, values, name=name)


def _format_number(value: float, precision: int) -> str:
    text = f"{value:.{precision}g}"
    return "0" if text == "-0" else text


# Output layouts: "source" keeps the clip's own channels; "rotations" is the layout every common
# reader agrees on (three.js's BVHLoader adds position channels to the OFFSET, Blender and bvhio
# let them replace it): roots with 6 channels and OFFSET 0, other joints with rotations only.
LAYOUTS = ("source", "rotations")
_ROOT_ROTATION = ("Zrotation", "Xrotation", "Yrotation")  # for a root that has no rotation channels
_STILL_TOLERANCE = 1e-6  # a position channel whose range is under this share of the longest bone is constant


class BvhLayoutWarning(UserWarning):
    """A joint keeps position channels in the "rotations" layout because they really move."""


def rotations_layout(motion: Motion) -> tuple[Motion, list[str]]:
    """The same motion in the "rotations" layout, and a warning per joint that keeps position channels.

    Roots get Xposition Yposition Zposition plus their rotation channels and OFFSET 0; every other
    joint gets its rotation channels only, with its constant position in the OFFSET. A non-root
    joint whose position channels move keeps them, with OFFSET 0 so that adding and replacing
    readers still agree. Rotation values are copied unchanged; world positions are the same.
    """
    sk = motion.skeleton
    frames, joints = motion.frame_count, sk.joint_count
    local = motion.translations if frames else sk.offsets[None]
    bones = np.linalg.norm(local[0, sk.parents >= 0], axis=1)
    still = _STILL_TOLERANCE * max(float(bones.max(initial=0.0)), 1e-12)
    travel = np.ptp(local, axis=0).max(axis=1)
    # Source columns: the clip's channels, then every joint's (x, y, z) translation, then a zero.
    translation_column = sk.channel_count + 3 * np.arange(joints)
    zero_column = sk.channel_count + 3 * joints
    offsets = np.zeros((joints, 3))
    channels: list[tuple[str, ...]] = []
    columns: list[int] = []
    notes: list[str] = []
    for j, name in enumerate(sk.names):
        start = int(sk.channel_starts[j])
        rotation = [c for c in sk.channels[j] if c in ROTATION_CHANNELS]
        rotation_columns = [start + sk.channels[j].index(c) for c in rotation]
        is_root = sk.parents[j] < 0
        if is_root and not rotation:
            rotation, rotation_columns = list(_ROOT_ROTATION), [zero_column] * 3
        if is_root or travel[j] > still:
            channels.append(POSITION_CHANNELS + tuple(rotation))
            columns.extend([translation_column[j], translation_column[j] + 1, translation_column[j] + 2])
            if not is_root:
                notes.append(f"joint {name!r}: its position channels move (by up to {travel[j]:.4g} clip units), "
                             f"so it keeps them, with OFFSET 0")
        else:
            offsets[j] = local[0, j]
            channels.append(tuple(rotation))
        columns.extend(rotation_columns)
    source = np.concatenate([motion.channels, motion.translations.reshape(frames, 3 * joints),
                             np.zeros((frames, 1))], axis=1)
    skeleton = Skeleton(sk.names, sk.parents, offsets, tuple(channels), sk.end_sites)
    return Motion(skeleton, motion.frame_time, source[:, columns], name=motion.name, meta=dict(motion.meta)), notes


def write_bvh(motion: Motion, path: str | os.PathLike | None = None, precision: int = 6,
              layout: str = "source") -> str:
    """Write a Motion as BVH text (and to `path` when given) in one of LAYOUTS; returns the text.

    layout="rotations" rewrites the channels with `rotations_layout` and issues a BvhLayoutWarning
    per joint that keeps moving position channels.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"unknown BVH layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    if layout == "rotations":
        motion, notes = rotations_layout(motion)
        for note in notes:
            warnings.warn(note, BvhLayoutWarning, stacklevel=2)
    sk = motion.skeleton
    lines = ["HIERARCHY"]
    open_blocks: list[int] = []
    end_sites: dict[int, list[np.ndarray]] = {}
    for owner, offset in sk.end_sites:
        end_sites.setdefault(owner, []).append(offset)

    def vector(values) -> str:
        return " ".join(_format_number(float(v), precision) for v in values)

    def close_until(parent: int) -> None:
        while open_blocks and open_blocks[-1] != parent:
            joint = open_blocks.pop()
            indent = "  " * len(open_blocks)
            for offset in end_sites.get(joint, []):
                lines.extend([f"{indent}  End Site", f"{indent}  {{", f"{indent}    OFFSET {vector(offset)}",
                              f"{indent}  }}"])
            lines.append(f"{indent}}}")

    for j, name in enumerate(sk.names):
        parent = int(sk.parents[j])
        if parent >= 0 and parent not in open_blocks:
            raise ValueError(f"joint {name!r} comes after its parent {sk.names[parent]!r}'s block was closed: "
                             f"BVH needs the joints in depth-first order")
        close_until(parent)
        indent = "  " * len(open_blocks)
        lines.append(f"{indent}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        lines.append(f"{indent}{{")
        lines.append(f"{indent}  OFFSET {vector(sk.offsets[j])}")
        joint_channels = sk.channels[j]
        lines.append(f"{indent}  CHANNELS {len(joint_channels)}" + "".join(f" {c}" for c in joint_channels))
        open_blocks.append(j)
    close_until(-1)
    lines.append("MOTION")
    lines.append(f"Frames: {motion.frame_count}")
    lines.append(f"Frame Time: {motion.frame_time:.{max(precision, 7)}g}")
    values = np.where(motion.channels == 0, 0.0, motion.channels)  # no "-0" in the output
    width = values.shape[1]
    if width and motion.frame_count:
        row = " ".join([f"%.{precision}g"] * width)
        body = ("\n".join([row] * motion.frame_count)) % tuple(values.ravel().tolist())
        lines.append(body)
    else:
        lines.extend([""] * motion.frame_count)
    text = "\n".join(lines) + "\n"
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text
