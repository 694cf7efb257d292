"""Preview of a rollout: a filmstrip PNG of a few frames, or an animated GIF, every character, from the side.

Side view: orthographic projection on the x-z plane (the camera looks along +Y, the characters face +X,
to the right of the picture). The orthographic projection of a capsule is exactly a stadium (the
projected segment swept by a disc of the capsule's radius), drawn to scale in metres with equal aspect.
Characters stand side by side along x (``layout="side_by_side"``, a constant shift per character, as in
the USD stage's +Y offset but along the picture's horizontal, large enough that neighbours never overlap in
any panel, even when one has stopped and the next walks on) or on top of each other
(``layout="overlay"``); a legend names them in the colours of the USD stage.

A character that terminated (``Rollout.done``, or the stage's ``shapeverse:done`` samples) at frame k is
drawn in every panel after frame k frozen in its pose at frame k, greyed out and labelled
"terminated at k/fps s" (after a termination the environment may have reset it, so the recorded pose
would look like a fresh start); the legend gives the same time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapeverse_warp.atomic import atomic_output
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.io.usd import CapsuleSegments, capsule_segments
from shapeverse_warp.io.usd_read import read_usd_capsules

_ARC_POINTS = 10
TERMINATED_COLOR = (0.62, 0.62, 0.62)
"""Face colour of a character in the panels after its termination."""
TERMINATED_LABEL_COLOR = (0.75, 0.1, 0.1)


def stadium_polygon(a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """Outline of the 2-D stadium around segment a-b (points (2,)) with ``radius`` [m], shape (P, 2)."""
    d = b - a
    angle = np.arctan2(d[1], d[0]) if np.hypot(d[0], d[1]) > 1e-12 else 0.0
    arc = np.linspace(-0.5 * np.pi, 0.5 * np.pi, _ARC_POINTS)
    cap_b = b + radius * np.stack((np.cos(angle + arc), np.sin(angle + arc)), axis=-1)
    cap_a = a + radius * np.stack((np.cos(angle + np.pi + arc), np.sin(angle + np.pi + arc)), axis=-1)
    return np.concatenate((cap_b, cap_a))


def check_frames(frames) -> None:
    """A panel count must be an integer >= 1 (``--frames 0`` or ``-3`` used to draw one panel); a list of
    frame indices must not be empty.

    Raises:
        ExportError: naming ``frames`` (``--frames`` on the command line) and the value.
    """
    if np.isscalar(frames):
        if isinstance(frames, (bool, np.bool_)) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ExportError(f"frames (--frames): {frames!r} must be a whole number of panels >= 1")
    elif len(frames) == 0:
        raise ExportError("frames: an empty list of frame indices; give at least one")


def _pick_frames(frame_count: int, count: int) -> np.ndarray:
    count = max(1, min(int(count), frame_count))
    return np.unique(np.round(np.linspace(0, frame_count - 1, count)).astype(np.int64))


def side_by_side_shifts(ends: np.ndarray, radius: np.ndarray, gap_m: float) -> np.ndarray:
    """Horizontal shift per character [m], constant over the panels, such that in every panel character
    n + 1 starts at least ``gap_m`` to the right of where character n ends.

    A constant shift keeps relative progress visible; it must hold for every panel, not on average: a
    character frozen at its termination pose (or one that walks slower) would otherwise be caught up by
    the one placed to its left.

    Args:
        ends: capsule ends projected on the picture (x, z) [m], shape (F, N, B, 2, 2).
        radius: capsule radius [m], shape (N, B).
        gap_m: smallest gap between neighbours [m].

    Returns:
        Shift [m] per character, shape (N,); the first character's centres its mean pelvis x on 0.
    """
    xs = ends[..., 0]  # (F, N, B, 2)
    lo = (xs.min(axis=-1) - radius[None]).min(axis=-1)  # (F, N)
    hi = (xs.max(axis=-1) + radius[None]).max(axis=-1)
    shift = np.zeros(ends.shape[1])
    shift[0] = -float(ends[:, 0, 0, :, 0].mean())
    for n in range(1, ends.shape[1]):
        shift[n] = float(np.max(hi[:, n - 1] + shift[n - 1] + gap_m - lo[:, n]))
    return shift


def _segments_of(source, frames, names, path) -> CapsuleSegments:
    """Capsule segments of ``source`` (Rollout, CapsuleSegments or a stage path) at the chosen frames."""
    if isinstance(source, CapsuleSegments):
        segments = source
    else:
        if isinstance(source, Rollout):
            frame_count = source.frame_count
        else:
            from shapeverse_warp.io.usd_read import read_stage_summary

            info = read_stage_summary(source)
            frame_count = int(info["end_time_code"] - info["start_time_code"]) + 1
        picked = _pick_frames(frame_count, frames) if np.isscalar(frames) else np.asarray(frames, np.int64)
        if picked.min() < 0 or picked.max() >= frame_count:
            raise ExportError(f"{path}: frames {picked.tolist()} outside 0..{frame_count - 1}")
        if isinstance(source, Rollout):
            segments = capsule_segments(source, picked, names=names)
        else:
            segments = read_usd_capsules(source, picked)
    if names is not None:
        segments.names = list(names)
    return segments


class _Layout:
    """Everything the panels share: projected ends, depth, termination, per-character shift, limits."""

    def __init__(self, segments: CapsuleSegments, layout: str, gap_m: float, path):
        endpoints = np.array(segments.endpoints, dtype=np.float64)
        stop = segments.termination_frames
        self.stop = np.full(endpoints.shape[1], -1, np.int64) if stop is None else np.asarray(stop, np.int64)
        # after[f, n]: panel f shows a frame after character n's termination.
        self.after = (self.stop[None, :] >= 0) & (np.asarray(segments.frames)[:, None] > self.stop[None, :])
        if segments.final_endpoints is not None:
            endpoints = np.where(self.after[:, :, None, None, None], segments.final_endpoints[None], endpoints)
        self.ends = endpoints[..., [0, 2]]  # (F, N, B, 2, 2): x, z
        self.depth = endpoints[..., 1].mean(axis=-1)  # (F, N, B): y, larger = farther from the camera
        self.radius = radius = segments.radius
        self.frame_total, self.character_count = self.ends.shape[:2]
        if not np.all(np.isfinite(self.ends)):
            raise ExportError(f"{path}: capsule positions are not finite")
        ends = self.ends
        self.shift = np.zeros(self.character_count)
        if layout == "side_by_side":
            self.shift = side_by_side_shifts(ends, radius, gap_m)
        self.z_top = float(np.max(ends[..., 1]) + radius.max()) + (0.35 if self.after.any() else 0.1)
        self.z_bottom = min(-0.05, float(np.min(ends[..., 1]) - radius.max()) - 0.05)
        self.panel_x = []
        for f in range(self.frame_total):
            xs = ends[f, :, :, :, 0] + self.shift[:, None, None]
            r = radius[:, :, None]
            self.panel_x.append((float((xs - r).min()), float((xs + r).max())))
        self.span = max(x1 - x0 for x0, x1 in self.panel_x) + 0.3


def _draw_panel(ax, segments: CapsuleSegments, lay: _Layout, f: int, ghost: bool, title: bool = True) -> None:
    """Draw panel ``f`` (capsules, ghosts, termination labels, ground) into ``ax``.

    The capsules of every character are one collection (in depth order, farthest first) and the ghosts another:
    two artists per panel instead of one per capsule, whose per-artist overhead was most of an animation's time
    (one Polygon per capsule: 0.2 s a frame for 6 characters on a 2-core CPU)."""
    from matplotlib.collections import PolyCollection

    ends, radius, shift, after, stop = lay.ends, lay.radius, lay.shift, lay.after, lay.stop
    x0, x1 = lay.panel_x[f]
    mid = 0.5 * (x0 + x1)
    order = np.dstack(np.unravel_index(np.argsort(-lay.depth[f], axis=None), lay.depth[f].shape))[0]
    if ghost and segments.ghost_endpoints is not None:
        g = segments.ghost_endpoints[f][..., [0, 2]]
        verts, edges = [], []
        for n in range(lay.character_count):
            if after[f, n]:
                continue  # no ghost for a character that is no longer tracking
            for b in range(g.shape[1]):
                verts.append(stadium_polygon(g[n, b, 0] + (shift[n], 0.0), g[n, b, 1] + (shift[n], 0.0), radius[n, b]))
                edges.append((*segments.colors[n][:3], 0.6))
        if verts:
            ax.add_collection(PolyCollection(verts, closed=True, facecolors="none", edgecolors=edges,
                                             linewidths=0.5, linestyles="--"), autolim=False)
    verts, faces, edges, styles = [], [], [], []
    for n, b in order:
        color = np.array(TERMINATED_COLOR if after[f, n] else segments.colors[n][:3], dtype=np.float64)
        alpha = 0.5 if after[f, n] else 0.95
        # Farther bodies (larger y, the character's left when facing +X) a little darker.
        shade = 0.75 if lay.depth[f, n, b] > lay.depth[f, n, 0] + 1e-3 else 1.0
        verts.append(stadium_polygon(ends[f, n, b, 0] + (shift[n], 0.0), ends[f, n, b, 1] + (shift[n], 0.0),
                                     radius[n, b]))
        faces.append((*(color * shade), alpha))
        edges.append((*(color * 0.5), alpha))
        styles.append(":" if after[f, n] else "-")
    ax.add_collection(PolyCollection(verts, closed=True, facecolors=faces, edgecolors=edges, linewidths=0.6,
                                     linestyles=styles), autolim=False)
    for n in np.flatnonzero(after[f]):
        xs = ends[f, n, :, :, 0] + shift[n]
        top = float(np.max(ends[f, n, :, :, 1] + radius[n][:, None]))
        ax.text(
            0.5 * (float(xs.min()) + float(xs.max())),
            top + 0.04,
            f"terminated at\n{stop[n] / segments.fps:.2f} s",
            ha="center",
            va="bottom",
            fontsize=6,
            color=TERMINATED_LABEL_COLOR,
            fontweight="bold",
        )
    ax.axhline(0.0, color="0.35", linewidth=1.2)
    ax.axhspan(lay.z_bottom, 0.0, color="0.85", zorder=0)
    ax.set_xlim(mid - 0.5 * lay.span, mid + 0.5 * lay.span)
    ax.set_ylim(lay.z_bottom, lay.z_top)
    ax.set_aspect("equal")
    frame = int(segments.frames[f])
    if title:
        ax.set_title(f"t = {frame / segments.fps:.2f} s (frame {frame})", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.set_xlabel("x [m]", fontsize=7)


def _legend(fig, segments: CapsuleSegments, lay: _Layout, columns: int = 6) -> None:
    from matplotlib.patches import Patch

    stop = lay.stop
    labels = [str(name) for name in segments.names]
    labels = [f"{name} ({n})" if labels.count(name) > 1 else name for n, name in enumerate(labels)]
    labels = [
        f"{label} (terminated at {stop[n] / segments.fps:.2f} s)" if stop[n] >= 0 else label
        for n, label in enumerate(labels)
    ]
    handles = [Patch(facecolor=segments.colors[n], label=labels[n]) for n in range(lay.character_count)]
    fig.legend(
        handles=handles, loc="outside lower center", ncol=min(lay.character_count, columns), fontsize=7,
        frameon=False
    )


def _default_title(segments: CapsuleSegments, lay: _Layout) -> str:
    title = f"side view, {lay.character_count} characters, {segments.fps:g} Hz"
    if np.any(lay.stop >= 0):
        title += f"; {int(np.sum(lay.stop >= 0))} terminated (grey: frozen at the termination frame)"
    return title


def _full_title(label: str | None, title: str | None, segments: CapsuleSegments, lay: _Layout) -> str:
    """``label`` (what the picture shows, e.g. the rollout from clip time 0 and its MPJPE) above ``title``
    (default: character count, frame rate, terminations)."""
    return "\n".join(part for part in (label, title or _default_title(segments, lay)) if part)


def write_preview_png(
    source: Rollout | CapsuleSegments | str | os.PathLike,
    path,
    frames: int | list[int] = 6,
    *,
    layout: str = "side_by_side",
    gap_m: float = 0.3,
    ghost: bool = True,
    dpi: int = 110,
    max_width_in: float = 16.0,
    title: str | None = None,
    names=None,
    label: str | None = None,
    progress: bool = False,
) -> Path:
    """Draw a filmstrip PNG of a rollout (or of a USD stage written by ``write_usd``).

    Args:
        source: a :class:`Rollout`, precomputed :class:`CapsuleSegments`, or the path of a USD stage
            (transforms are then read back from the file with pxr).
        path: output PNG; parent folders are created; written to a temp name, then renamed.
        frames: number of panels (frames spread evenly over the rollout) or explicit frame indices.
        layout: ``"side_by_side"`` (characters shifted along x so that neighbours are at least ``gap_m``
            apart in every panel, :func:`side_by_side_shifts`) or ``"overlay"`` (drawn where they are).
        gap_m: gap between side-by-side characters [m].
        ghost: draw the reference ghosts (dashed outlines) when the source has them.
        dpi: resolution [pixels per inch].
        max_width_in: the filmstrip wraps onto more rows beyond this width [in].
        title: figure title (default: character count and frame rate).
        label: lines above the title saying what the picture shows (the evaluation: the rollout from clip
            time 0 and its MPJPE beside the mean over the start phases).
        names: legend names per character (default: the rollout's or the stage's names).
        progress: a bar over the panels drawn, then one step for the file (stderr).

    Returns:
        The written path.
    """
    # A Figure with an Agg canvas, never pyplot: no global backend state, safe in any process.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if layout not in ("side_by_side", "overlay"):
        raise ExportError(f"{path}: layout {layout!r} must be 'side_by_side' or 'overlay'")
    check_frames(frames)
    segments = _segments_of(source, frames, names, path)
    lay = _Layout(segments, layout, gap_m, path)
    frame_total = lay.frame_total
    panel_h = lay.z_top - lay.z_bottom
    panel_in = 2.6  # panel height [in]
    panel_w = panel_in * lay.span / panel_h + 0.35
    columns = min(frame_total, max(1, int(max_width_in // panel_w)))
    rows = -(-frame_total // columns)
    fig = Figure(
        figsize=(max(4.0, columns * panel_w + 0.4), rows * (panel_in + 0.6) + 0.7), layout="constrained"
    )
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, columns, squeeze=False).reshape(-1)
    for ax in axes[frame_total:]:
        ax.set_visible(False)
    from shapeverse_warp.progress import bar

    # Drawing the panels is quick; rendering the file (every capsule of every character) is most of the time.
    steps = bar(total=frame_total + 1, desc=f"drawing {Path(path).name}", unit="step", disable=not progress)
    for f, ax in enumerate(axes[:frame_total]):
        _draw_panel(ax, segments, lay, f, ghost)
        if f % columns == 0:
            ax.set_ylabel("z [m]", fontsize=7)
        steps.update(1)
    _legend(fig, segments, lay)
    fig.suptitle(_full_title(label, title, segments, lay), fontsize=9)
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    steps.update(1)
    steps.close()
    return Path(path).expanduser()


ANIMATION_FPS = 15.0
"""Frame rate of the animated preview [Hz] (every k-th rollout frame)."""


def animation_frames(frame_count: int, rollout_fps: float, fps: float) -> np.ndarray:
    """Rollout frames an animation at ``fps`` shows: every k-th, k = round(rollout_fps / fps) >= 1."""
    if not (np.isfinite(fps) and fps > 0):
        raise ExportError(f"fps (--fps): {fps!r} must be a positive number of frames per second")
    stride = max(1, int(round(rollout_fps / fps)))
    return np.arange(0, frame_count, stride, dtype=np.int64)


def write_preview_gif(
    source: Rollout | str | os.PathLike,
    path,
    *,
    fps: float = ANIMATION_FPS,
    layout: str = "side_by_side",
    gap_m: float = 0.3,
    ghost: bool = True,
    width_px: int = 720,
    colors: int = 64,
    title: str | None = None,
    names=None,
    label: str | None = None,
    progress: bool = False,
) -> Path:
    """Write an animated GIF of a rollout (or of a USD stage): the filmstrip's side view, one frame after
    the other, the view following the characters (Pillow writes the GIF; frames are drawn by matplotlib).

    Args:
        source: a :class:`Rollout` or the path of a USD stage written by ``write_usd``.
        path: output ``.gif``; written to a temporary name, then renamed.
        fps: animation frame rate [Hz]; every k-th rollout frame is shown, k = round(rollout fps / fps),
            each for k / (rollout fps) s, so the animation plays in real time.
        layout, gap_m, ghost, title, names: as for :func:`write_preview_png`.
        width_px: width of the animation [pixels].
        colors: palette size (2..256); fewer colours give a smaller file.
        progress: show a bar over the frames drawn (stderr).

    Returns:
        The written path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    if layout not in ("side_by_side", "overlay"):
        raise ExportError(f"{path}: layout {layout!r} must be 'side_by_side' or 'overlay'")
    if Path(path).suffix.lower() != ".gif":
        raise ExportError(f"{path}: an animated preview is a .gif file")
    if not 2 <= int(colors) <= 256:
        raise ExportError(f"{path}: colors (--colors) {colors!r} must be between 2 and 256")
    if not 160 <= int(width_px) <= 4096:
        raise ExportError(f"{path}: width_px (--width) {width_px!r} must be between 160 and 4096 pixels")
    if isinstance(source, Rollout):
        frame_count, rollout_fps = source.frame_count, float(source.fps)
    else:
        from shapeverse_warp.io.usd_read import read_stage_summary

        info = read_stage_summary(source)
        frame_count = int(info["end_time_code"] - info["start_time_code"]) + 1
        rollout_fps = float(info["time_codes_per_second"])
    picked = animation_frames(frame_count, rollout_fps, fps)
    segments = _segments_of(source, list(picked), names, path)
    lay = _Layout(segments, layout, gap_m, path)
    dpi = 100
    panel_h = lay.z_top - lay.z_bottom
    width_in = width_px / dpi
    height_in = min(width_in * 1.2, max(2.0, (width_in - 0.6) * panel_h / lay.span + 1.2))
    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.subplots()
    _legend(fig, segments, lay, columns=3)
    fig.suptitle(_full_title(label, title, segments, lay), fontsize=8)
    images = []
    palette = None
    from shapeverse_warp.progress import bar

    for f in bar(range(lay.frame_total), desc=f"drawing {Path(path).name}", unit="frame", disable=not progress):
        # The previous frame's capsules, labels and ground go; the axes, its ticks and labels stay (ax.clear()
        # rebuilt every tick and label each frame: half of a frame's time).
        for artist in [*ax.collections, *ax.texts, *ax.lines, *ax.patches]:
            artist.remove()
        _draw_panel(ax, segments, lay, f, ghost)
        if f == 0:
            ax.set_ylabel("z [m]", fontsize=7)
        canvas.draw()
        if f == 0:
            # The layout of the first frame serves every frame: no constrained-layout pass per frame (a third
            # of the time), and no panel that shifts with its title's width.
            fig.set_layout_engine("none")
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
        if palette is None:
            # One palette for every frame (from the first): no flicker, and frames that share colours.
            palette = rgb.quantize(colors=int(colors), method=Image.Quantize.MEDIANCUT)
        images.append(rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    # GIF delays are whole centiseconds: per-frame delays from the rounded times keep real time overall.
    times_cs = np.round(100.0 * np.append(picked, picked[-1] + (picked[1] - picked[0] if len(picked) > 1 else 1))
                        / rollout_fps).astype(np.int64)
    durations = [int(10 * max(1, d)) for d in np.diff(times_cs)]
    with atomic_output(path, suffix=".gif") as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations,
                       loop=0, optimize=True, disposal=1)
    return Path(path).expanduser()
