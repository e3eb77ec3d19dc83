"""Draws the stack's state (bus.BusState) with viser, redrawing each part only when it changed:
scenes as batched meshes, UAVs with trails, reference paths, commanded waypoints and value
candidates, the chosen UAV's camera views, the episode panel, the metrics table, the training
curves and the services alive."""

import threading
import time

import numpy as np
import viser
import viser.uplot

from . import geometry
from .bus import BusState, log

UAV_COLOR = (255, 0, 255)  # magenta: no city or object colour is near it
TRAIL_COLOR = (255, 120, 0)
REFERENCE_COLOR = (0, 170, 80)
WAYPOINT_COLOR = (255, 220, 0)
GAP_M = 60.0  # between scenes laid side by side
VIEWS = ["front", "left", "right", "rear", "down"]
DISPLAY_PX = 128  # camera views are shown at least this wide
CURVE_COLORS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#46f0f0"]


def segments(points):
    """(N-1, 2, 3) line segments through N points."""
    p = np.asarray(points, np.float32).reshape(-1, 3)
    return np.stack([p[:-1], p[1:]], axis=1)


class Dashboard:
    def __init__(self, server: viser.ViserServer, state: BusState, hidden_kinds=()):
        self.server, self.state = server, state
        self.hidden_kinds = set(hidden_kinds)
        self.seen = {}  # part -> the version last drawn
        self.offsets = {}  # scene id -> x offset, in order of first appearance
        self.uav_nodes = {}  # worker -> dict of handles
        self.kind_nodes = {}  # kind -> [batched mesh handles]
        self.camera_placed = False
        self.scene_names = set()
        self.ticks = 0  # drawing rounds that sent something
        server.scene.set_up_direction("+z")
        # No environment map: its reflections whiten every colour. The default lights and an
        # ambient one keep each surface a multiple of the albedo the cameras see.
        server.scene.configure_environment_map(hdri=None)
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        server.scene.add_light_ambient("/ambient", intensity=0.6)
        server.initial_camera.far = 20000.0
        gui = server.gui
        gui.configure_theme(control_width="large")
        with gui.add_folder("UAV"):
            self.choice = gui.add_dropdown("worker", ["(none yet)"])
            self.look = gui.add_button("look at it")
            self.look.on_click(lambda event: self._look_at(event.client))
            self.episode_md = gui.add_markdown("*no episode yet*")
        with gui.add_folder("cameras"):
            blank = np.zeros((8, 8, 3), np.uint8)
            tabs = gui.add_tab_group()
            with tabs.add_tab("RGB"):
                self.rgb = {v: gui.add_image(blank, label=v) for v in VIEWS}
            with tabs.add_tab("depth"):
                self.depth = {v: gui.add_image(blank, label=v) for v in VIEWS}
        with gui.add_folder("metrics"):
            self.table_md = gui.add_markdown("*no results yet*")
        with gui.add_folder("training curves"):
            self.curve_choice = gui.add_dropdown("curve", ["(none yet)"])
            self.curve_choice.on_update(lambda _: self.seen.pop("curves", None))
            self.plot = gui.add_uplot(
                data=(np.zeros(1), np.zeros(1)),
                series=(viser.uplot.Series(label="iteration"), viser.uplot.Series(label="-")),
                scales={"x": viser.uplot.Scale(time=False)},
                aspect=1.6,
            )
        self.scene_folder = gui.add_folder("scene")
        with self.scene_folder:
            self.kind_boxes = {}
            self.scenes_md = gui.add_markdown("*no scene yet*")
        with gui.add_folder("services"):
            self.services_md = gui.add_markdown("*none seen*")
        self.choice.on_update(lambda _: self._chosen_changed())

    def changed(self, part):
        v = self.state.version(part)
        if self.seen.get(part) == v:
            return False
        self.seen[part] = v
        return True

    def draw(self):
        """One round: redraw what changed since the last. Returns whether anything was sent."""
        sent = False
        with self.server.atomic():
            for part, fn in [
                ("scenes", self._scenes),
                ("uavs", self._uavs),
                ("episodes", self._episode_panel),
                ("frames", self._frames),
                ("tables", self._tables),
                ("curves", self._curves),
                ("services", self._services),
            ]:
                if self.changed(part):
                    try:
                        fn()
                    except Exception as e:  # one odd message must not stop the drawing
                        log(f"drawing {part}: {e!r}")
                    sent = True
        if sent:
            self.ticks += 1
        return sent

    # scenes ---------------------------------------------------------------------------------
    def _offset(self, scene):
        if scene not in self.offsets:
            with self.state.lock:
                known = [
                    (s, g) for s, g in self.state.scenes.items() if g is not None and s in self.offsets
                ]
            x = max((self.offsets[s] + g["size"][0] + GAP_M for s, g in known), default=0.0)
            self.offsets[scene] = x
        return np.array([self.offsets[scene], 0.0, 0.0])

    def _scenes(self):
        with self.state.lock:
            ready = {s: g for s, g in self.state.scenes.items() if g is not None}
        for scene, g in sorted(ready.items()):
            name = f"/scenes/{scene}"
            if name in self.scene_names:
                continue
            off = self._offset(scene)
            for b in geometry.batches(g, off):
                handle = self.server.scene.add_batched_meshes_simple(
                    f"{name}/{b.kind}_{b.shape}",
                    vertices=b.vertices,
                    faces=b.faces,
                    batched_wxyzs=b.wxyzs,
                    batched_positions=b.positions,
                    batched_scales=b.scales,
                    batched_colors=b.colors,
                    flat_shading=True,
                    cast_shadow=False,
                    receive_shadow=False,
                    visible=b.kind not in self.hidden_kinds,
                )
                self.kind_nodes.setdefault(b.kind, []).append(handle)
                if b.kind not in self.kind_boxes:
                    with self.scene_folder:
                        box = self.server.gui.add_checkbox(
                            f"show {b.kind}", b.kind not in self.hidden_kinds
                        )
                    box.on_update(lambda _, k=b.kind, bx=box: self._show_kind(k, bx.value))
                    self.kind_boxes[b.kind] = box
            self.server.scene.add_label(
                f"{name}/label", f"scene {scene}", position=tuple(off + [0.0, -20.0, 0.0])
            )
            self.scene_names.add(name)
            self.scenes_md.content = f"{len(self.scene_names)} scene(s) drawn"
            if not self.camera_placed:
                self._place_camera(off, g["size"])

    def _show_kind(self, kind, visible):
        for h in self.kind_nodes.get(kind, []):
            h.visible = visible

    def _place_camera(self, off, size):
        sx, sy = size
        centre = off + np.array([sx / 2, sy / 2, 0.0])
        position = centre + np.array([0.0, -0.6 * sy, 0.65 * max(sx, sy)])
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(centre)
        for client in self.server.get_clients().values():
            client.camera.position = tuple(position)
            client.camera.look_at = tuple(centre)
        self.camera_placed = True

    # UAVs -----------------------------------------------------------------------------------
    def _uavs(self):
        with self.state.lock:
            uavs = {w: (u.scene, dict(u.pose), u.waypoint, list(u.candidates), list(u.trail))
                    for w, u in self.state.uavs.items()}
            references = {w: (e.get("scene", 0), e.get("reference_path", []), e.get("target"))
                          for w, e in self.state.episodes.items()}
        workers = sorted(uavs)
        if list(self.choice.options) != workers and workers:
            current = self.choice.value
            self.choice.options = workers
            if current in workers:
                self.choice.value = current
        for w, (scene, pose, waypoint, candidates, trail) in uavs.items():
            off = self._offset(scene)
            nodes = self.uav_nodes.get(w)
            if nodes is None:
                nodes = self.uav_nodes[w] = {
                    "body": self.server.scene.add_icosphere(
                        f"/uavs/{w}/body", radius=1.0, color=UAV_COLOR, cast_shadow=False
                    ),
                    "label": self.server.scene.add_label(f"/uavs/{w}/label", w),
                }
            p = off + np.asarray(pose["position"], float)
            radius = self._uav_radius(scene)
            if nodes.get("radius") != radius:  # the scene's size arrives after the first pose
                nodes["body"].radius = radius
                nodes["radius"] = radius
            nodes["body"].position = tuple(p)
            nodes["label"].position = tuple(p + [0.0, 0.0, 10.0])
            self._line(nodes, "trail", f"/uavs/{w}/trail", [off + t for t in np.asarray(trail)],
                       TRAIL_COLOR, 3.0)
            ref_scene, ref, target = references.get(w, (scene, [], None))
            if ref:
                roff = self._offset(ref_scene)
                self._line(nodes, "reference", f"/uavs/{w}/reference",
                           [roff + r for r in np.asarray(ref, float)], REFERENCE_COLOR, 2.5)
            if target is not None:
                self._point(nodes, "target", f"/uavs/{w}/target",
                            [self._offset(ref_scene) + np.asarray(target, float)], REFERENCE_COLOR, 8.0)
            if waypoint is not None:
                wp = off + np.asarray(waypoint["position"], float)
                self._line(nodes, "command", f"/uavs/{w}/command", [p, wp], WAYPOINT_COLOR, 3.0)
            else:
                self._line(nodes, "command", f"/uavs/{w}/command", [], WAYPOINT_COLOR, 3.0)
            if candidates:
                pts = [off + np.asarray(c["waypoint"]["position"], float) for c in candidates]
                colors = geometry.value_colors([c["value"] for c in candidates])
                self._point(nodes, "candidates", f"/uavs/{w}/candidates", pts, colors, 3.0)
            elif "candidates" in nodes:
                nodes["candidates"].visible = False
        if self.choice.value in uavs:
            self._episode_panel()

    def _uav_radius(self, scene):
        """Big enough to be seen over the whole scene: a 25th of its size, 8 m at least."""
        with self.state.lock:
            g = self.state.scenes.get(scene)
        return max(8.0, max(g["size"]) / 25.0) if g else 8.0

    def _line(self, nodes, part, name, points, color, thickness):
        if len(points) < 2:
            if part in nodes:
                nodes[part].visible = False
            return
        segs = segments(points)
        old = nodes.get(part)
        if old is not None:
            old.points = segs
            old.visible = True
        else:
            nodes[part] = self.server.scene.add_line_segments(
                name, points=segs, colors=color, thickness=thickness, thickness_units="screen"
            )

    def _point(self, nodes, part, name, points, colors, size):
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        old = nodes.get(part)
        if old is not None and len(old.points) == len(pts):
            old.points = pts
            old.colors = colors if np.ndim(colors) > 1 else np.tile(colors, (len(pts), 1))
            old.visible = True
            return
        if old is not None:
            old.remove()
        nodes[part] = self.server.scene.add_point_cloud(
            name, points=pts, colors=colors, point_size=size, precision="float32"
        )

    def _chosen_changed(self):
        self.seen.pop("frames", None)
        self.seen.pop("episodes", None)

    def _look_at(self, client):
        with self.state.lock:
            u = self.state.uavs.get(self.choice.value)
            if u is None:
                return
            p = self._offset(u.scene) + np.asarray(u.pose["position"], float)
        if client is not None:
            client.camera.look_at = tuple(p)
            client.camera.position = tuple(p + [-60.0, -60.0, 60.0])

    # panels ---------------------------------------------------------------------------------
    def _episode_panel(self):
        w = self.choice.value
        with self.state.lock:
            e = dict(self.state.episodes.get(w, {}))
            u = self.state.uavs.get(w)
            step, hint, dist = (u.step, u.hint, u.distance) if u else (0, None, None)
        if not e and u is None:
            return
        lines = [f"**{w}** - episode `{e.get('episode_id', u.episode_id if u else '?')}`"]
        if e:
            lines.append(f"> {e.get('instruction', '')}")
            lines.append(
                f"split **{e.get('split') or '-'}**, level **{e.get('level', '-')}**, "
                f"target: {e.get('target_category', '?')}"
            )
        lines.append(f"step **{step}**, hint: **{hint or '-'}**")
        if dist is not None:
            lines.append(f"distance to the target: **{dist:.1f} m**")
        if e.get("end"):
            outcome = "success" if e.get("success") else "failure"
            lines.append(f"ended: **{e['end']}** after {e.get('steps')} steps ({outcome})")
        self.episode_md.content = "\n\n".join(lines)

    def _frames(self):
        with self.state.lock:
            f = self.state.frames.get(self.choice.value)
        if f is None:
            return
        for frame in f.get("frames", []):
            view, w, h = frame.get("view"), int(frame["width"]), int(frame["height"])
            if view not in self.rgb:
                continue
            try:
                up = max(1, DISPLAY_PX // max(w, 1))  # small frames, shown with big pixels
                rgb = geometry.rgb_image(frame["rgb"], w, h)
                depth = geometry.colormap_depth(frame["depth"], w, h)
                self.rgb[view].image = rgb.repeat(up, 0).repeat(up, 1)
                self.depth[view].image = depth.repeat(up, 0).repeat(up, 1)
            except (KeyError, ValueError) as err:
                log(f"camera frame of {self.choice.value}/{view}: {err}")

    def _tables(self):
        with self.state.lock:
            tables = dict(self.state.tables)
            counters = dict(self.state.counters)
        fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
        groups = []
        for run, table in sorted(tables.items()):
            for r in table if isinstance(table, list) else []:
                rows = [
                    f"**{run}**: {r.get('method')}, {r.get('split') or '-'}, {r.get('level')}"
                    f" ({r.get('policy_errors', 0)} policy errors)",
                    "",
                    "| | n | SR | OSR | SPL | NE (m) |",
                    "|---|---:|---:|---:|---:|---:|",
                ]
                for part in ("full", "easy", "hard"):
                    t = r.get("table", {}).get(part, {})
                    rows.append(
                        f"| {part} | {t.get('count', 0)} | {fmt(t.get('success_rate_pct'))} "
                        f"| {fmt(t.get('oracle_success_rate_pct'))} | {fmt(t.get('spl_pct'))} "
                        f"| {fmt(t.get('navigation_error_m'))} |"
                    )
                groups.append("\n".join(rows))
        progress = [
            f"**{run}**: {c.get('episodes_done', 0)}/{c.get('episodes_total', 0)} episodes, "
            f"{c.get('steps_per_s', 0.0):.0f} steps/s"
            for run, c in sorted(counters.items())
        ]
        self.table_md.content = "\n\n".join(progress + groups) or "*no results yet*"

    def _curves(self):
        with self.state.lock:
            curves = dict(self.state.curves)
        options = sorted(
            {f"{run}: {k}" for run, pts in curves.items() for p in pts for k in p.get("values", {})}
        )
        if not options:
            return
        if list(self.curve_choice.options) != options:
            current = self.curve_choice.value
            self.curve_choice.options = options
            # The reward first, until someone picks another.
            default = next((o for o in options if o.endswith(": reward")), options[0])
            self.curve_choice.value = current if current in options else default
        run, key = self.curve_choice.value.split(": ", 1)
        pts = [p for p in curves.get(run, []) if key in p.get("values", {})]
        x = np.array([p["iteration"] for p in pts], float)
        y = np.array([p["values"][key] for p in pts], float)
        self.plot.series = (viser.uplot.Series(label="iteration"),
                            viser.uplot.Series(label=key, stroke=CURVE_COLORS[0], width=2))
        self.plot.data = (x, y)

    def _services(self):
        with self.state.lock:
            services = list(self.state.services)
        lines = []
        for name, status in services:
            if status is None:
                lines.append(f"- **{name}**: alive")
            else:
                counters = ", ".join(f"{k} {v}" for k, v in sorted(status.get("counters", {}).items()))
                lines.append(f"- **{name}** {status.get('version', '')}: alive, "
                             f"up {status.get('uptime_s', 0):.0f} s; {counters}")
        self.services_md.content = "\n".join(lines) or "*none seen*"


def run(server, state, hidden_kinds, stop: threading.Event, hz=20.0, poll_s=1.0, stats_s=10.0):
    """Draws at up to `hz` until `stop`; polls metrics and services every `poll_s` on a helper
    thread, and logs the update rate every `stats_s`."""
    dash = Dashboard(server, state, hidden_kinds)

    def poller():
        while not stop.is_set():
            state.poll()
            stop.wait(poll_s)

    threading.Thread(target=poller, name="poll", daemon=True).start()
    period, since, ticks0 = 1.0 / hz, time.monotonic(), 0
    while not stop.is_set():
        t0 = time.monotonic()
        dash.draw()
        if t0 - since >= stats_s:
            rate = (dash.ticks - ticks0) / (t0 - since)
            log(f"{rate:.1f} updates/s sent, {len(server.get_clients())} client(s), "
                f"{state.undecodable} undecodable message(s)")
            since, ticks0 = t0, dash.ticks
        stop.wait(max(0.0, period - (time.monotonic() - t0)))
    return dash
