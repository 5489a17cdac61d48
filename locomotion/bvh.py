"""Reading and writing BVH in every common dialect.

The hierarchy is parsed iteratively (no recursion limit); the MOTION block is parsed
in one vectorised pass and checked line by line only with array operations.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .skeleton import ALL_CHANNELS, Motion, Skeleton


class BvhError(ValueError):
    """A malformed BVH file; `line` is the 1-based line the problem is on (if known)."""

    def __init__(self, message: str, line: int | None = None, source: str = ""):
        self.line = line
        self.source = source
        self.reason = message
        where = f"line {line}: " if line is not None else ""
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{where}{message}")


@dataclass(frozen=True)
class BvhLimits:
    """Guards against files that would exhaust memory or time."""

    max_joints: int = 1000
    max_depth: int = 256
    max_frames: int = 1_000_000
    max_bytes: int = 256 * 1024 * 1024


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
    return data, label


def _tokens_with_lines(text: str):
    """Yield (token, line) over the header, with braces split off as their own tokens."""
    for number, line in enumerate(text.splitlines(), start=1):
        for token in line.replace("{", " { ").replace("}", " } ").split():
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
    tokens = list(_tokens_with_lines(text))
    if not tokens or tokens[0][0].upper() != "HIERARCHY":
        raise BvhError("missing HIERARCHY at the start of the file", tokens[0][1] if tokens else 1, label)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: list[tuple[int, np.ndarray]] = []
    # Stack entries: joint index, or -2 for an End Site block.
    stack: list[int] = []
    pending: tuple[str, int, int] | None = None  # (kind, joint index, line) awaiting '{'
    seen: set[str] = set()
    i, n = 1, len(tokens)
    roots = 0

    def take(what: str) -> tuple[str, int]:
        nonlocal i
        if i >= n:
            raise BvhError(f"file ends inside the hierarchy while reading {what}", tokens[-1][1], label)
        token = tokens[i]
        i += 1
        return token

    while i < n:
        token, line = take("a keyword")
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
            end_sites.append((stack[-1], np.zeros(3)))
            pending = ("End Site", -2, line)
        elif token == "{":
            if pending is None:
                raise BvhError("'{' without a joint before it", line, label)
            stack.append(pending[1])
            if len(stack) > limits.max_depth:
                raise BvhError(f"hierarchy nested deeper than {limits.max_depth} (limit)", line, label)
            pending = None
        elif token == "}":
            if pending is not None:
                raise BvhError(f"expected '{{' after {pending[0]}", line, label)
            if not stack:
                raise BvhError("unbalanced braces: '}' with no open block", line, label)
            stack.pop()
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
        raise BvhError(f"unbalanced braces: {len(stack)} block(s) not closed before MOTION",
                       tokens[-1][1], label)
    if roots == 0:
        raise BvhError("the hierarchy has no ROOT joint", tokens[0][1], label)
    return Skeleton(tuple(names), np.array(parents), np.array(offsets), tuple(channels), tuple(end_sites))


def _find_motion(data: bytes, label: str) -> int:
    """Byte offset of the MOTION keyword at the start of a line."""
    position = 0
    while True:
        position = data.find(b"MOTION", position)
        if position < 0:
            lines = data.count(b"\n") + 1
            raise BvhError("missing MOTION section", lines, label)
        before = data[position - 1:position] if position else b"\n"
        after = data[position + 6:position + 7]
        if before in (b"\n", b"\r", b" ", b"\t") and after in (b"", b"\n", b"\r", b" ", b"\t"):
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
    if not sep or " ".join(head.split()).lower() != key.decode().lower():
        raise BvhError(f"expected '{key.decode()}:' line, got {line_text[:60]!r}", line_number, label)
    return value.strip(), end + 1 if end < len(data) else end, line_number


def _tokens_per_line(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a uint8 text block: number of tokens on each line and each line's start offset."""
    space = (block == 32) | (block == 9) | (block == 13) | (block == 10)
    newline = np.flatnonzero(block == 10)
    starts_token = ~space
    starts_token[1:] &= space[:-1]
    line_of_token = np.searchsorted(newline, np.flatnonzero(starts_token), side="left")
    counts = np.bincount(line_of_token, minlength=len(newline) + 1)
    line_starts = np.concatenate([[0], newline + 1])
    return counts, line_starts


def _parse_frames(data: bytes, start: int, expected_frames: int, width: int, label: str,
                  first_line: int) -> np.ndarray:
    block = data[start:]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        values = np.fromstring(block, dtype=np.float64, sep=" ") if block.strip() else np.zeros(0)
    raw = np.frombuffer(block, dtype=np.uint8)
    counts, line_starts = _tokens_per_line(raw)
    nonblank = np.flatnonzero(counts)
    total_tokens = int(counts.sum())
    if values.size != total_tokens:
        # fromstring stopped at a token that is not a number: find it for the message.
        bad_index = values.size
        cumulative = np.cumsum(counts)
        line_index = int(np.searchsorted(cumulative, bad_index, side="right"))
        line_start = int(line_starts[line_index])
        line_end = block.find(b"\n", line_start)
        text = block[line_start:line_end if line_end >= 0 else len(block)].decode("utf-8", "replace")
        frame = int(np.searchsorted(nonblank, line_index)) + 1
        bad_token = next((t for t in text.split() if not _is_float(t)), text.strip()[:20])
        raise BvhError(f"frame {frame}: {bad_token!r} is not a number", first_line + line_index, label)
    if width == 0:
        return np.zeros((expected_frames, 0))
    wrong = nonblank[counts[nonblank] != width]
    if wrong.size:
        line_index = int(wrong[0])
        frame = int(np.searchsorted(nonblank, line_index)) + 1
        raise BvhError(f"frame {frame} has {int(counts[line_index])} values, expected {width} "
                       f"(one per channel)", first_line + line_index, label)
    if nonblank.size != expected_frames:
        raise BvhError(f"'Frames: {expected_frames}' but the file has {nonblank.size} frame lines",
                       first_line + (int(nonblank[-1]) if nonblank.size else 0), label)
    frames = values.reshape(expected_frames, width)
    finite = np.isfinite(frames)
    if not finite.all():
        frame_index, column = np.argwhere(~finite)[0]
        raise BvhError(f"frame {frame_index + 1}, channel {column + 1}: value is not finite",
                       first_line + int(nonblank[frame_index]), label)
    return frames


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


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
    values = _parse_frames(data, cursor, frame_count, skeleton.channel_count, label, _line_of(data, cursor))
    name = Path(label).stem if label else ""
    return Motion(skeleton, frame_time, values, name=name)


def _format_number(value: float, precision: int) -> str:
    text = f"{value:.{precision}g}"
    return "0" if text == "-0" else text


def write_bvh(motion: Motion, path: str | os.PathLike | None = None, precision: int = 6) -> str:
    """Write a Motion as BVH text (and to `path` when given); returns the text."""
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
