"""A rollout in the browser: ``shapeverse view RUN_OR_STAGE`` serves it with viser (docs/VIEWER.md).

The scene is the USD stage's: one capsule mesh per body in its character's colour, the translucent
reference ghosts, the characters side by side with the stage's display offset, z up, a ground grid, and a
label over each character (name, height, mass, BMI, θ). The control panel has the timeline (play / pause,
frame slider, speed), the ghosts toggle, the body table, the selected body (the camera can follow it) and
its gait curves next to its reference's (:mod:`shapeverse_warp.analysis.gait` on the body frames rebuilt
from the stage, :func:`shapeverse_warp.viewer.data.body_rollout`).

:func:`export_html` writes one self-contained HTML file (viser's client with the recording embedded): it
opens in a browser without Python and plays the scene with the client's own timeline (play / pause, scrub,
speed) and scene tree (where the ghosts can be hidden).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from shapeverse_warp.atomic import atomic_output
from shapeverse_warp.errors import ExportError
from shapeverse_warp.viewer.data import ViewerData

SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x")
"""Playback speeds of the timeline (multiples of real time)."""
GHOST_OPACITY = 0.3
"""Opacity of the reference ghosts (the stage's displayOpacity)."""
LABEL_LIFT_M = 0.25
"""Height of a character's label above its head [m]."""
_AXES = ("X", "Y", "Z")


def capsule_mesh(radius: float, height: float, axis: str = "Z", segments: int = 16, rings: int = 5):
    """Triangle mesh of a capsule centred at the origin: a cylinder of length ``height`` [m] along ``axis``
    capped by two hemispheres of ``radius`` [m] (USD's ``Capsule`` with the same attributes).

    Returns:
        (vertices (V, 3) float32 [m], faces (F, 3) int32), closed, outward-facing (counter-clockwise).
    """
    if not (radius > 0 and height >= 0):
        raise ExportError(f"capsule: radius {radius} must be > 0 and height {height} >= 0")
    # Latitude rings from the bottom pole to the top pole; the two equators coincide when height = 0.
    lat = np.concatenate((np.linspace(-0.5 * np.pi, 0.0, rings + 1), np.linspace(0.0, 0.5 * np.pi, rings + 1)))
    z_shift = np.concatenate((np.full(rings + 1, -0.5 * height), np.full(rings + 1, 0.5 * height)))
    lon = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring_rows = [
        np.stack((radius * np.cos(a) * np.cos(lon), radius * np.cos(a) * np.sin(lon),
                  np.full(segments, radius * np.sin(a) + dz)), axis=-1)
        for a, dz in zip(lat[1:-1], z_shift[1:-1])
    ]
    bottom = np.array([[0.0, 0.0, -0.5 * height - radius]])
    top = np.array([[0.0, 0.0, 0.5 * height + radius]])
    vertices = np.concatenate([bottom, *ring_rows, top])
    ring_count = len(ring_rows)
    faces = []
    j = np.arange(segments)
    k = (j + 1) % segments
    first = 1
    faces += [np.stack((np.zeros(segments, int), first + k, first + j), axis=-1)]
    for r in range(ring_count - 1):
        a0, a1 = 1 + r * segments, 1 + (r + 1) * segments
        faces += [np.stack((a0 + j, a0 + k, a1 + k), axis=-1), np.stack((a0 + j, a1 + k, a1 + j), axis=-1)]
    last = 1 + (ring_count - 1) * segments
    top_index = len(vertices) - 1
    faces += [np.stack((np.full(segments, top_index), last + j, last + k), axis=-1)]
    faces = np.concatenate(faces).astype(np.int32)
    if axis != "Z":
        # Cyclic permutation keeps the orientation: Z -> X takes (x, y, z) to (z, x, y), Z -> Y to (y, z, x).
        vertices = vertices[:, [2, 0, 1]] if axis == "X" else vertices[:, [1, 2, 0]]
    return vertices.astype(np.float32), faces


def unique_labels(names) -> list[str]:
    """Display names made unique for a menu: a repeated name gets its index, ``"size 0 (2)"``."""
    names = [str(n) for n in names]
    return [f"{name} ({n})" if names.count(name) > 1 else name for n, name in enumerate(names)]


def _rgb255(color) -> tuple[int, int, int]:
    return tuple(int(round(255 * min(max(c, 0.0), 1.0))) for c in color)


def _wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, np.float64)[..., [3, 0, 1, 2]]


def body_rows(data: ViewerData) -> list[dict]:
    """One row per character: name, height [m], mass [kg], BMI, θ, termination time [s] or None."""
    rows = []
    for n, name in enumerate(data.names):
        meta = data.metadata[n]
        stop = int(data.termination_frame[n]) if len(data.termination_frame) else -1
        rows.append({"name": name, "height_m": meta["height_m"], "mass_kg": meta["mass_kg"],
                     "bmi": meta["bmi"], "theta": meta["theta"],
                     "terminated_s": stop / data.fps if stop >= 0 else None})
    return rows


def body_table_markdown(data: ViewerData, selected: int | None = None) -> str:
    """The body table of the control panel (markdown), the selected body in bold."""
    lines = ["| body | height [m] | mass [kg] | BMI | θ | terminated |", "|---|---:|---:|---:|---:|---|"]
    for n, row in enumerate(body_rows(data)):
        name = f"**{row['name']}**" if n == selected else row["name"]
        stop = "no" if row["terminated_s"] is None else f"{row['terminated_s']:.2f} s"
        if row["terminated_s"] is None and not data.done_recorded:
            stop = "–"
        lines.append(f"| {name} | {row['height_m']:.2f} | {row['mass_kg']:.1f} | {row['bmi']:.1f} | "
                     f"{row['theta']:.2f} | {stop} |")
    return "\n".join(lines)


def label_text(data: ViewerData, n: int) -> str:
    """The label over character ``n``: name, height, mass, BMI, θ."""
    meta = data.metadata[n]
    return (f"{data.names[n]}\n{meta['height_m']:.2f} m  {meta['mass_kg']:.1f} kg  BMI {meta['bmi']:.1f}  "
            f"θ {meta['theta']:.2f}")


def gait_curves(data: ViewerData, skip_seconds: float = 0.5) -> list[dict]:
    """Per character: knee flexion over time [deg] and its mean gait cycle, for the body and its reference.

    Returns:
        One dict per character: ``time_s`` (T,), ``knee_deg`` (T,), ``reference_knee_deg`` (T,) or None,
        ``cycle_pct`` (101,), ``knee_cycle_deg`` (101,) or None (no complete cycle), ``reference_cycle_deg``,
        ``cycles`` (count), ``note`` (why there is no cycle, or None).
    """
    from shapeverse_warp.analysis.gait import CYCLE_SAMPLES, analyze_gait
    from shapeverse_warp.viewer.data import body_rollout

    rollout = body_rollout(data)
    reference = body_rollout(data, ghost=True) if data.ghost_pos is not None else None
    skip = min(skip_seconds, 0.5 * data.frame_count / data.fps)
    out = []
    for n in range(data.character_count):
        gait = analyze_gait(rollout, n, skip_seconds=skip)
        ref = analyze_gait(reference, n, skip_seconds=skip) if reference is not None else None
        out.append({
            "time_s": np.arange(data.frame_count) / data.fps,
            "knee_deg": gait.knee_deg,
            "reference_knee_deg": None if ref is None else ref.knee_deg,
            "cycle_pct": np.linspace(0.0, 100.0, CYCLE_SAMPLES),
            "knee_cycle_deg": gait.knee_curves.mean(axis=0) if gait.cycle_count else None,
            "reference_cycle_deg": ref.knee_curves.mean(axis=0) if ref is not None and ref.cycle_count else None,
            "cycles": gait.cycle_count,
            "note": gait.no_cycle_reason(),
        })
    return out


class RolloutScene:
    """The rollout's scene nodes in a viser server; :meth:`show_frame` poses every capsule at a frame."""

    def __init__(self, server, data: ViewerData, ghosts: bool = True, label_details: bool = True):
        """Add the nodes; ``ghosts=False`` leaves the reference ghosts out of the scene; labels give the name
        only unless ``label_details`` (then height, mass, BMI and θ too)."""
        self.server = server
        self.data = data
        self.frame = 0
        scene = server.scene
        scene.set_up_direction("+z")
        extent = data.capsule_pos[..., :2].reshape(-1, 2)
        lo = extent.min(axis=0) + data.display_offset[:, :2].min(axis=0) - 2.0
        hi = extent.max(axis=0) + data.display_offset[:, :2].max(axis=0) + 2.0
        center = 0.5 * (lo + hi)
        scene.add_grid("/ground", width=float(hi[0] - lo[0]), height=float(hi[1] - lo[1]), plane="xy",
                       cell_size=0.5, section_size=1.0, position=(float(center[0]), float(center[1]), 0.0),
                       plane_color=(235, 235, 230), plane_opacity=1.0, shadow_opacity=0.2)
        self.characters = []  # per character: list of capsule handles
        self.ghosts = []
        self.labels = []
        self.ghost_roots = []
        colors = data.colors
        for n, prim in enumerate(data.prim_names):
            offset = tuple(float(x) for x in data.display_offset[n])
            scene.add_frame(f"/bodies/{prim}", show_axes=False, position=offset)
            handles = []
            for b in range(data.capsule_radius.shape[1]):
                vertices, faces = capsule_mesh(float(data.capsule_radius[n, b]), float(data.capsule_height[n, b]),
                                               data.capsule_axis[n][b])
                handles.append(scene.add_mesh_simple(
                    f"/bodies/{prim}/b{b:02d}", vertices, faces, color=_rgb255(colors[n]),
                    position=data.capsule_pos[0, n, b], wxyz=_wxyz(data.capsule_quat[0, n, b])))
            self.characters.append(handles)
            text = label_text(data, n) if label_details else data.names[n]
            self.labels.append(scene.add_label(f"/bodies/{prim}/label", text,
                                               position=self._label_position(0, n), anchor="bottom-center"))
            if data.ghost_pos is not None and ghosts:
                self.ghost_roots.append(scene.add_frame(f"/ghosts/{prim}", show_axes=False, position=offset))
                ghost_color = _rgb255(tuple(0.5 + 0.5 * c for c in colors[n]))
                ghost_handles = []
                for b in range(data.capsule_radius.shape[1]):
                    vertices, faces = capsule_mesh(float(data.capsule_radius[n, b]),
                                                   float(data.capsule_height[n, b]), data.capsule_axis[n][b])
                    ghost_handles.append(scene.add_mesh_simple(
                        f"/ghosts/{prim}/b{b:02d}", vertices, faces, color=ghost_color, opacity=GHOST_OPACITY,
                        cast_shadow=False, position=data.ghost_pos[0, n, b],
                        wxyz=_wxyz(data.ghost_quat[0, n, b])))
                self.ghosts.append(ghost_handles)

    def _label_position(self, frame: int, n: int) -> tuple[float, float, float]:
        pelvis = self.data.capsule_pos[frame, n, 0]
        top = float(np.max(self.data.capsule_pos[frame, n, :, 2] + self.data.capsule_radius[n]
                           + 0.5 * self.data.capsule_height[n]))
        return float(pelvis[0]), float(pelvis[1]), top + LABEL_LIFT_M

    def set_ghosts_visible(self, visible: bool) -> None:
        """Show or hide every reference ghost."""
        for root in self.ghost_roots:
            root.visible = bool(visible)

    def show_frame(self, frame: int) -> None:
        """Pose every capsule (and ghost, and label) at ``frame``; the messages reach clients atomically."""
        data = self.data
        frame = int(np.clip(frame, 0, data.frame_count - 1))
        self.frame = frame
        with self.server.atomic():
            for n, handles in enumerate(self.characters):
                for b, handle in enumerate(handles):
                    handle.position = data.capsule_pos[frame, n, b]
                    handle.wxyz = _wxyz(data.capsule_quat[frame, n, b])
                self.labels[n].position = self._label_position(frame, n)
            for n, handles in enumerate(self.ghosts):
                for b, handle in enumerate(handles):
                    handle.position = data.ghost_pos[frame, n, b]
                    handle.wxyz = _wxyz(data.ghost_quat[frame, n, b])

    def world_pelvis(self, frame: int, n: int) -> np.ndarray:
        """Pelvis capsule centre of character ``n`` at ``frame`` in the displayed world [m]."""
        return self.data.capsule_pos[frame, n, 0] + self.data.display_offset[n]

    def home_camera(self, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A three-quarter front view at frame 0 of character ``n`` (None: of every character): (camera
        position, look-at point) [m], far enough to frame the characters' spread along +Y."""
        data = self.data
        chars = range(data.character_count) if n is None else [n]
        pelvis = np.stack([self.world_pelvis(0, i) for i in chars])
        look = pelvis.mean(axis=0)
        spread = float(np.ptp(pelvis[:, 1])) if len(pelvis) > 1 else 0.0
        direction = np.array([1.0, -1.2, 0.35])
        return look + direction / np.linalg.norm(direction) * (3.5 + 1.1 * spread), look


class RolloutViewer:
    """The served viewer: :class:`RolloutScene` plus the control panel (timeline, ghosts, bodies, gait)."""

    def __init__(self, server, data: ViewerData, gait: bool = True):
        self.server = server
        self.data = data
        self.scene = RolloutScene(server, data, label_details=False)  # the body table has the details
        self.playing = False
        self._clock = (time.monotonic(), 0.0)  # (wall time, frame) when playback last (re)started
        self._lock = threading.Lock()
        self._stop = threading.Event()
        position, look = self.scene.home_camera()
        server.initial_camera.position = tuple(position)
        server.initial_camera.look_at = tuple(look)
        gui = server.gui
        gui.configure_theme(control_width="large")
        gui.add_markdown(f"**{Path(data.source).name}** — {data.character_count} bodies, "
                         f"{data.frame_count} frames at {data.fps:g} Hz "
                         f"({(data.frame_count - 1) / data.fps:.2f} s)")
        with gui.add_folder("Timeline"):
            self.play_button = gui.add_button("Play", icon=None)
            self.slider = gui.add_slider("Frame", min=0, max=max(1, data.frame_count - 1), step=1, initial_value=0)
            self.time_text = gui.add_text("Time [s]", initial_value=self._time_label(0), disabled=True)
            self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self.loop = gui.add_checkbox("Loop", initial_value=True)
        with gui.add_folder("Display"):
            self.ghost_box = gui.add_checkbox("Reference ghosts", initial_value=data.ghost_pos is not None,
                                              disabled=data.ghost_pos is None)
            self.labels_box = gui.add_checkbox("Labels", initial_value=True)
        with gui.add_folder("Bodies"):
            self.table = gui.add_markdown(body_table_markdown(data, 0))
            self.body_labels = unique_labels(data.names)
            self.body = gui.add_dropdown("Selected body", tuple(self.body_labels),
                                         initial_value=self.body_labels[0])
            self.follow = gui.add_checkbox("Camera follows it", initial_value=True)
            self.home = gui.add_button("Camera: view every body")
        self.curves = gait_curves(data) if gait else None
        self.knee_plot = self.cycle_plot = self.cycle_note = None
        if self.curves is not None:
            with gui.add_folder("Gait of the selected body"):
                self.knee_plot = gui.add_uplot(*self._knee_series(0), title="left knee flexion [deg] over time [s]",
                                               scales={"x": {"time": False}}, aspect=1.6)
                self.cycle_plot = gui.add_uplot(*self._cycle_series(0), title="left knee flexion [deg], mean "
                                                "gait cycle [%]", scales={"x": {"time": False}}, aspect=1.6)
                self.cycle_note = gui.add_markdown(self._cycle_note(0))

        @self.play_button.on_click
        def _(_event):
            self.set_playing(not self.playing)

        @self.slider.on_update
        def _(_event):
            self._show(int(self.slider.value), from_slider=True)

        @self.speed.on_update
        def _(_event):
            with self._lock:
                self._clock = (time.monotonic(), float(self.scene.frame))

        @self.ghost_box.on_update
        def _(_event):
            self.scene.set_ghosts_visible(self.ghost_box.value)

        @self.labels_box.on_update
        def _(_event):
            for label in self.scene.labels:
                label.visible = self.labels_box.value

        @self.body.on_update
        def _(_event):
            n = self.selected
            self.table.content = body_table_markdown(data, n)
            if self.curves is not None:
                self.knee_plot.data = self._knee_series(n)[0]
                self.knee_plot.series = self._knee_series(n)[1]
                self.cycle_plot.data = self._cycle_series(n)[0]
                self.cycle_plot.series = self._cycle_series(n)[1]
                self.cycle_note.content = self._cycle_note(n)
            if self.follow.value:
                self._aim_cameras(n)

        @self.home.on_click
        def _(_event):
            position, look = self.scene.home_camera()
            for client in self.server.get_clients().values():
                with client.atomic():
                    client.camera.look_at = look
                    client.camera.position = position

        self._thread = threading.Thread(target=self._run, name="shapeverse-viewer-playback", daemon=True)
        self._thread.start()

    @property
    def selected(self) -> int:
        """Index of the selected body."""
        return self.body_labels.index(self.body.value)

    def _time_label(self, frame: int) -> str:
        return f"{frame / self.data.fps:.2f} / {(self.data.frame_count - 1) / self.data.fps:.2f}"

    def _knee_series(self, n: int):
        c = self.curves[n]
        color = "#{:02x}{:02x}{:02x}".format(*_rgb255(self.data.colors[n]))
        data = [c["time_s"], c["knee_deg"]]
        series = [{"label": "time [s]"}, {"label": self.data.names[n], "stroke": color, "width": 2}]
        if c["reference_knee_deg"] is not None:
            data.append(c["reference_knee_deg"])
            series.append({"label": "reference", "stroke": "#808080", "width": 1.5, "dash": [6, 4]})
        return tuple(np.asarray(d, np.float64) for d in data), tuple(series)

    def _cycle_series(self, n: int):
        c = self.curves[n]
        color = "#{:02x}{:02x}{:02x}".format(*_rgb255(self.data.colors[n]))
        nan = np.full_like(c["cycle_pct"], np.nan)
        body = c["knee_cycle_deg"] if c["knee_cycle_deg"] is not None else nan
        ref = c["reference_cycle_deg"] if c["reference_cycle_deg"] is not None else nan
        return ((c["cycle_pct"], body, ref),
                ({"label": "cycle [%]"}, {"label": self.data.names[n], "stroke": color, "width": 2},
                 {"label": "reference", "stroke": "#808080", "width": 1.5, "dash": [6, 4]}))

    def _cycle_note(self, n: int) -> str:
        c = self.curves[n]
        if c["note"]:
            return c["note"]
        return f"{c['cycles']} complete gait cycle{'s' if c['cycles'] != 1 else ''} (left heel strike to the next)"

    def set_playing(self, playing: bool) -> None:
        """Start or pause playback from the current frame."""
        with self._lock:
            self.playing = bool(playing)
            self._clock = (time.monotonic(), float(self.scene.frame))
        self.play_button.label = "Pause" if self.playing else "Play"

    def _aim_cameras(self, n: int, previous: np.ndarray | None = None) -> None:
        """Move every client's camera with body ``n``: by its pelvis displacement since ``previous``, or to
        the home view of it."""
        target = self.scene.world_pelvis(self.scene.frame, n)
        for client in self.server.get_clients().values():
            camera = client.camera
            if previous is None:
                offset = np.asarray(camera.position) - np.asarray(camera.look_at)
                with client.atomic():
                    camera.look_at = target
                    camera.position = target + offset
            else:
                delta = target - previous
                with client.atomic():
                    camera.look_at = np.asarray(camera.look_at) + delta
                    camera.position = np.asarray(camera.position) + delta

    def _show(self, frame: int, from_slider: bool = False) -> None:
        n = self.selected
        before = self.scene.world_pelvis(self.scene.frame, n)
        self.scene.show_frame(frame)
        if not from_slider and int(self.slider.value) != frame:
            self.slider.value = frame
        self.time_text.value = self._time_label(frame)
        if self.follow.value:
            self._aim_cameras(n, previous=before)

    def _run(self) -> None:
        """Playback: advance the frame at the rollout's rate times the speed (frames are dropped, not
        delayed, when drawing is slower)."""
        while not self._stop.wait(1.0 / 60.0):
            with self._lock:
                if not self.playing:
                    continue
                start_wall, start_frame = self._clock
                speed = float(self.speed.value.rstrip("x"))
                frame = start_frame + (time.monotonic() - start_wall) * self.data.fps * speed
                last = self.data.frame_count - 1
                if frame > last:
                    if self.loop.value and last > 0:
                        frame %= last + 1
                        self._clock = (time.monotonic(), frame)
                    else:
                        frame = last
                        self.playing = False
            if int(frame) != self.scene.frame:
                self._show(int(frame))
            if not self.playing:
                self.play_button.label = "Play"

    def close(self) -> None:
        """Stop the playback thread."""
        self._stop.set()
        self._thread.join(timeout=5.0)


def _server(host: str, port: int, verbose: bool = False):
    try:
        import viser
    except ModuleNotFoundError as exc:
        raise ExportError("the viewer needs viser: pip install 'shapeverse_warp[viewer]'") from exc
    return viser.ViserServer(host=host, port=port, verbose=verbose)


def serve(data: ViewerData, host: str = "127.0.0.1", port: int = 8080, gait: bool = True, verbose: bool = True):
    """Start a viser server showing ``data``; returns (server, :class:`RolloutViewer`). The server runs in
    background threads: call ``server.stop()`` and ``viewer.close()`` when done."""
    server = _server(host, port, verbose=verbose)
    try:
        viewer = RolloutViewer(server, data, gait=gait)
    except BaseException:
        server.stop()
        raise
    return server, viewer


def export_frames(data: ViewerData, fps: float | None = None) -> np.ndarray:
    """Frame indices an export plays: every frame, or every k-th for a lower rate ``fps`` [Hz]."""
    if fps is None or fps >= data.fps:
        return np.arange(data.frame_count)
    if not fps > 0:
        raise ExportError(f"export fps {fps!r} must be > 0")
    stride = max(1, int(round(data.fps / fps)))
    return np.arange(0, data.frame_count, stride)


def export_html(data: ViewerData, path, fps: float | None = 30.0, ghosts: bool = True) -> Path:
    """Write a self-contained HTML player of the rollout (viser's static client with the scene recording).

    Args:
        data: the rollout.
        path: output .html file; written to a temporary name, then renamed.
        fps: playback samples per second [Hz] (every k-th frame for a rate below the rollout's; None: all).
        ghosts: include the reference ghosts (they can be hidden in the page's scene tree).

    Returns:
        The written path.
    """
    path = Path(path).expanduser()
    if path.suffix.lower() not in (".html", ".htm"):
        raise ExportError(f"{path}: an export is an .html file")
    frames = export_frames(data, fps)
    # viser prints its server banner (and "Server stopped") whatever ``verbose`` says; an export serves nothing
    # (the server only records the scene), so that output is swallowed rather than shown as if one ran.
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        html = _record_html(data, frames, ghosts)
    with atomic_output(path, suffix=path.suffix) as tmp:
        tmp.write_text(html, encoding="utf-8")
    return path


def _record_html(data: ViewerData, frames: np.ndarray, ghosts: bool) -> str:
    """The scene recording of :func:`export_html` as viser's self-contained HTML page."""
    server = _server("127.0.0.1", 8090, verbose=False)
    try:
        scene = RolloutScene(server, data, ghosts=ghosts)
        position, look = scene.home_camera()
        server.initial_camera.position = tuple(position)
        server.initial_camera.look_at = tuple(look)
        serializer = server.get_scene_serializer()
        step = (frames[1] - frames[0]) / data.fps if len(frames) > 1 else 1.0 / data.fps
        for frame in frames:
            scene.show_frame(int(frame))
            serializer.insert_sleep(float(step))
        return serializer.as_html()
    finally:
        server.stop()
