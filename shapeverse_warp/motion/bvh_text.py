"""The text of a BVH file (:mod:`shapeverse_warp.motion.bvh`): line ends normalized, the hierarchy parsed without
recursion (any depth), the frame block parsed in one pass into a preallocated array, errors naming the line.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapeverse_warp.motion import _common

_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}
_KEYWORDS = {"JOINT", "End", "}", "{", "OFFSET", "CHANNELS", "ROOT", "MOTION", "Site"}
"""Tokens of the hierarchy that end a joint's channel list: one of them where a channel name is due means the
CHANNELS count is larger than the names listed."""


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0
    end_offset: np.ndarray | None = None
    children: list[int] = field(default_factory=list)


def _parse_hierarchy(path: Path, text: str):
    """Joints (parents before children) and the channel count, parsed with an explicit stack."""
    tokens = [(tok, line_no) for line_no, line in enumerate(text.splitlines(), start=1) for tok in line.split()]
    pos = 0

    def take(expect=None):
        nonlocal pos
        if pos >= len(tokens):
            raise _common.fail(path, "end of file", f"expected {expect or 'more data'}; truncated file?")
        tok, line = tokens[pos]
        pos += 1
        if expect is not None and tok != expect:
            raise _common.fail(path, f"line {line}", f"expected {expect!r}, got {tok!r}")
        return tok, line

    def number(what, limit=None):
        tok, line = take()
        try:
            value = float(tok)
        except ValueError:
            raise _common.fail(path, f"line {line}", f"{what}: non-numeric value {tok!r}") from None
        if not np.isfinite(value):
            raise _common.fail(path, f"line {line}", f"{what}: value {tok!r} is not finite")
        if limit is not None and abs(value) > limit:
            raise _common.fail(path, f"line {line}", f"{what}: {tok} is beyond ±{limit:g} file units; no rig is "
                                                     "that large in any unit (a broken OFFSET?)")
        return value

    def offset(what):
        return np.array([number(what, _common.MAX_OFFSET_UNITS) for _ in range(3)])

    take("HIERARCHY")
    take("ROOT")
    joints: list[_Joint] = []
    channel_count = 0
    stack: list[int] = []  # open joints
    parent = -1
    while True:
        name, line = take()
        if name == "{":
            raise _common.fail(path, f"line {line}", "joint without a name")
        take("{")
        take("OFFSET")
        joint = _Joint(name, parent, offset(f"{name} OFFSET"))
        index = len(joints)
        joints.append(joint)
        if parent >= 0:
            joints[parent].children.append(index)
        stack.append(index)
        tok, line = take()
        if tok == "CHANNELS":
            count_tok, line = take()
            if not count_tok.isdigit() or int(count_tok) not in (0, 1, 2, 3, 6):
                raise _common.fail(path, f"line {line}", f"joint {name!r}: bad channel count {count_tok!r}")
            count = int(count_tok)
            for _ in range(count):
                ch, line = take()
                if ch not in _CHANNELS:
                    if ch in _KEYWORDS:
                        listed = " ".join(joint.channels) or "none"
                        raise _common.fail(path, f"line {line}", f"joint {name!r}: CHANNELS {count} but "
                                                                 f"{len(joint.channels)} channel names ({listed}) "
                                                                 f"before {ch!r}; give {count} names or the "
                                                                 "right count")
                    raise _common.fail(path, f"line {line}", f"joint {name!r}: unknown channel name {ch!r}")
                if ch in joint.channels:
                    raise _common.fail(path, f"line {line}", f"joint {name!r}: channel {ch} given twice (CHANNELS "
                                                             f"{count} {' '.join(joint.channels + [ch])}); each "
                                                             "axis takes at most one rotation and one position "
                                                             "channel")
                joint.channels.append(ch)
            joint.channel_start = channel_count
            channel_count += len(joint.channels)
            tok, line = take()
        # Inside the open joint: End Site blocks, closing braces, or the next JOINT.
        while True:
            current = joints[stack[-1]]
            if tok == "JOINT":
                parent = stack[-1]
                break
            if tok == "End":
                take("Site")
                take("{")
                take("OFFSET")
                current.end_offset = offset(f"{current.name} End Site OFFSET")
                take("}")
            elif tok == "}":
                stack.pop()
                if not stack:
                    return joints, channel_count
            else:
                raise _common.fail(path, f"line {line}", f"unexpected {tok!r} in joint {current.name!r}")
            tok, line = take()


_MOTION = re.compile(r"^[ \t]*MOTION\b", re.MULTILINE)
_HEADER = re.compile(r"\s*Frames:\s*(\S+)\s+Frame\s+Time:\s*(\S+)[^\n]*\n?")


def _scan_error(path: Path, data: str, first_line: int, channel_count: int):
    """The first non-numeric token of the frame block (slow path, only on error)."""
    index = 0
    for line_no, line in enumerate(data.splitlines(), start=first_line):
        for tok in line.split():
            try:
                float(tok)
            except ValueError:
                f, c = divmod(index, channel_count)
                return _common.fail(path, f"line {line_no}", f"frame {f} channel {c}: non-numeric value {tok!r}")
            index += 1
    return _common.fail(path, "frames", "unreadable frame data")


def parse_text(path: Path, text: str):
    """(joints, frame time [s], values (F, C)) of a BVH text."""
    match = _MOTION.search(text)
    hierarchy = text[: match.start()] if match else text
    joints, channel_count = _parse_hierarchy(path, hierarchy)
    if match is None:
        raise _common.fail(path, "MOTION", "missing section after the hierarchy; truncated file?")
    header = _HEADER.match(text, match.end())
    line = text.count("\n", 0, match.start()) + 2
    if header is None:
        raise _common.fail(path, f"line {line}", "expected 'Frames: N' and 'Frame Time: T' after MOTION")
    frames_tok, time_tok = header.group(1), header.group(2)
    if not frames_tok.isdigit():
        raise _common.fail(path, f"line {line}", f"Frames: non-numeric value {frames_tok!r}")
    frame_count = int(frames_tok)
    if frame_count == 0:
        raise _common.fail(path, "Frames", "zero frames")
    try:
        frame_time = float(time_tok)
    except ValueError:
        raise _common.fail(path, f"line {line + 1}", f"Frame Time: non-numeric value {time_tok!r}") from None
    if not (np.isfinite(frame_time) and frame_time > 0.0):
        raise _common.fail(path, "Frame Time", f"must be positive, got {time_tok}")
    _common.check_fps(path, "Frame Time", 1.0 / frame_time, given=f"{time_tok} s")
    data = text[header.end():]
    first_line = text.count("\n", 0, header.end()) + 1
    # Every value takes at least two bytes (a digit and a separator): a header may not claim more.
    if frame_count * max(channel_count, 1) > len(data) // 2 + 1:
        raise _common.fail(path, "Frames", f"{frame_count} frames of {channel_count} channels cannot fit in the "
                                           f"{len(data)} bytes after the header; truncated file or wrong count?")
    if channel_count == 0:
        values = np.zeros((frame_count, 0))
        if data.split():
            raise _common.fail(path, f"line {first_line}", "values after the header but the joints have no channels")
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                flat = np.fromstring(data, dtype=np.float64, sep=" ")
        except ValueError:
            raise _scan_error(path, data, first_line, channel_count) from None
        expected = frame_count * channel_count
        if flat.size < expected:
            f, c = divmod(flat.size, channel_count)
            raise _common.fail(path, f"frame {f}", f"expected {channel_count} values, file ends after {c}; "
                                                  "truncated file?")
        if flat.size > expected:
            raise _common.fail(path, "frames", f"{flat.size - expected} values after the last frame (the header "
                                               f"says {frame_count} frames of {channel_count} channels)")
        values = flat.reshape(frame_count, channel_count)
        del flat
    _common.check_finite(path, "frames", values)
    return joints, frame_time, values


def normalize_newlines(text: str) -> str:
    """CR LF (Windows) and lone CR (classic Mac OS) line ends as LF, so that line numbers in messages and the
    ``MOTION`` / ``Frames:`` lines are found alike whatever the file's line ends (a CR-only file has no LF at
    all). Copies the text only when it holds a CR."""
    if "\r" not in text:
        return text
    return text.replace("\r\n", "\n").replace("\r", "\n")
