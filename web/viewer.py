"""`Viewer`: the viser 3D view of a monitoring session and its panels."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import viser

from .auth import Access
from .camera import CameraPose, default_camera
from .colors import EventWatcher, LinkColorer
from .config import ViewerConfig
from .obstacles_view import ObstacleView
from .origin import refuse_foreign_origins
from .panels.common import Guard, notify
from .panels.controls import DEFAULT_MOTIONS, POLICIES, ControlPanel
from .panels.events import EventLogWindow
from .panels.recording import RecordingControls
from .panels.replay import ReplayPanel
from .panels.settings import SettingsPanel
from .protocol import MonitorBackend, ViewFrame
from .scene import RobotScene
from .shared import SharedPanels

log = logging.getLogger("web")
FOLLOW_DT = 0.5  # s between the teleoperation sliders' catch-ups with the targets in force


@dataclass
class _Client:
    guard: Guard
    controls: ControlPanel
    settings: SettingsPanel
    unlock: list  # token input widgets (empty without a token)
    log: EventLogWindow | None = None  # the wide event log, while open
    recording: RecordingControls | None = None  # Start/Stop (a backend that records)


class Viewer:
    """Serves the robot, its detector state and the operator controls with viser.

    `start()` creates the server (host/port of `cfg`; viser takes the next
    free port if busy, see `port`), draws the scene, builds the panels and
    starts the worker thread that pushes poses at `cfg.pose_hz` and panels
    at `cfg.panel_hz`. Everything the viewer does to the session goes through
    `backend` (see `web.protocol.MonitorBackend`).
    """

    def __init__(self, backend: MonitorBackend, cfg: ViewerConfig | None = None) -> None:
        self.cfg = cfg or ViewerConfig()
        self._b = backend
        self._access = Access(self.cfg.token)
        self._server: viser.ViserServer | None = None
        self._clients: dict[int, _Client] = {}
        self._clients_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.camera: CameraPose | None = None
        self._last_cycle = -1

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> None:
        if self._server is not None:
            raise RuntimeError("Viewer already started")
        model = self._b.model
        joints = list(self._b.joints)
        with refuse_foreign_origins(self.cfg.host, self.cfg.allow_hosts):
            server = viser.ViserServer(
                host=self.cfg.host, port=self.cfg.port, label=self.cfg.label, verbose=False
            )
        self._server = server
        _refuse_share(server)
        server.gui.configure_theme(show_share_button=False, control_width="large", show_logo=False)
        first = self._b.latest()
        self.camera = cam = default_camera(model)  # from qpos0: deterministic
        ic = server.initial_camera
        ic.position, ic.look_at, ic.up, ic.fov = cam.position, cam.look_at, cam.up, cam.fov

        self._scene = RobotScene(server, model, self._on_click)
        self._impacts_cleared = False  # `clear_marks` asked; `_draw` removes the markers
        links = list(dict.fromkeys(j.link for j in joints))
        self._links = links
        self._body_link = self._scene.link_index(links)  # (nbody,) into links, -1 none
        joint_link = np.array([links.index(j.link) for j in joints])
        self._joint_names = [j.name for j in joints]
        self._colorer = LinkColorer(joint_link, len(links), self.cfg.collision_hold)
        self._watcher = EventWatcher([j.id for j in joints])
        if first is not None:  # events before the view started are history, not news
            self._watcher.new_joints(first.events)
        self._shared = SharedPanels(server.gui, joints, self.cfg)
        # The timeline, only while replaying a recording (None otherwise): right under the
        # status, above the tabs (the sim's controls there refuse a replay anyway).
        after = self._shared.status.order + 0.5
        self._replay = ReplayPanel.maybe(server.gui, self._b, self._access, joints, after)
        self._obstacles = ObstacleView(
            server, self._b, self._shared.obstacles_tab, self._shared.status
        )
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self._thread = threading.Thread(target=self._run, name="jointguard-viewer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._clients_lock:
            for c in self._clients.values():
                c.settings.close()
            self._clients.clear()
        if self._server is not None:
            self._server.stop()
            self._server = None

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("Viewer not started")
        return self._server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.cfg.host}:{self.port}"

    @property
    def server(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("Viewer not started")
        return self._server

    # -- collision marks (the view's own state, shared by all viewers) ---------
    def keep_marks(self, on: bool) -> None:
        """Keep collided links marked until `clear_marks()` (True), or only for
        `cfg.collision_hold` s (False, the default)."""
        self._colorer.sticky = bool(on)
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.controls.sticky.value = bool(on)  # type: ignore[misc]  # viser 1.1.1 typing: value setter

    def clear_marks(self) -> None:
        """Forget every collision mark and remove the impact markers."""
        self._colorer.reset()
        self._impacts_cleared = True

    def show_labels(self, on: bool) -> None:
        """Label every monitored link with its joint's name and ID (for every viewer)."""
        names = {j.link: f"{j.name} · ID {j.id}" for j in self._b.joints}
        self._scene.show_labels(bool(on), names)

    def link_state(self, link: str) -> str:
        """The colour state the view currently shows for `link` ("normal", "collision", ...)."""
        return self._scene.state_of(link)

    # -- clients ---------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        try:
            self._build_client(client)
        except Exception:
            log.exception("building the panel of client %s failed", client.client_id)

    def _build_client(self, client: viser.ClientHandle) -> None:
        guard = Guard(client, self._access)
        locked = not self._access.allowed(client.client_id)
        f = self._b.latest()
        config = dict(f.config) if f is not None else {}
        current = None if f is None else f.motion
        motions = tuple(
            (f.motions if f is not None else ())
            or getattr(self._b, "motions", ())
            or DEFAULT_MOTIONS
        )
        unlock: list = []
        if self._access.required:
            with self._shared.access_folder:
                md = client.gui.add_markdown("Read-only view: enter the operator token to act.")
                tok = client.gui.add_text("operator token", "")
                btn = client.gui.add_button("Unlock controls")
            unlock = [md, tok, btn]
            btn.on_click(lambda ev: self._unlock(client, tok.value))
        policies = tuple(getattr(self._b, "policies", ()) or POLICIES)
        log = EventLogWindow(client, self._b.joints, self._shared.jump_to_event)

        def open_log() -> None:
            fr = self._b.latest()
            log.open(fr.events if fr else (), fr.hits if fr else (), fr.contacts if fr else ())

        recording = None
        if hasattr(self._b, "start_recording"):
            with self._shared.recording_folder:
                recording = RecordingControls(client.gui, guard, self._b)
            recording.set_locked(locked)
            recording.show(_recording_active(f))
        with self._shared.control_tab:
            controls = ControlPanel(
                client.gui,
                guard,
                self._b,
                motions,
                None if f is None else f.q_des,
                config,
                self._shared.status,
                _Marks(self),
                current,
                policies=policies,
                open_log=open_log,
            )
        with self._shared.settings_tab:
            settings = SettingsPanel(
                client.gui, guard, self._b, config, disabled=locked, policies=policies,
                presets=tuple(getattr(self._b, "presets", ())),
            )  # fmt: skip
        controls.set_disabled(locked)
        controls.show_stop(bool(f is not None and f.stop_latched))
        self._obstacles.connect(client, guard, locked=locked)
        with self._clients_lock:
            self._clients[client.client_id] = _Client(
                guard, controls, settings, unlock, log, recording
            )

    def _unlock(self, client: viser.ClientHandle, token: str) -> None:
        if not self._access.try_unlock(client.client_id, token.strip()):
            time.sleep(1.0)  # slows guessing; runs on viser's pool, not the event loop
            notify(client, "Wrong token", "The operator token does not match.", error=True)
            return
        with self._clients_lock:
            c = self._clients.get(client.client_id)
        if c is None:
            return
        c.controls.set_disabled(False)
        c.settings.set_disabled(False)
        if c.recording is not None:
            c.recording.set_locked(False)
        self._obstacles.unlock(client.client_id)
        md, *inputs = c.unlock
        md.content = "Operator controls unlocked for this browser tab."
        for h in inputs:
            h.visible = False
        notify(client, "Unlocked", "You can now hit, teleoperate and change settings.")

    def _disconnect(self, client: viser.ClientHandle) -> None:
        self._access.forget(client.client_id)
        self._obstacles.disconnect(client.client_id)
        with self._clients_lock:
            c = self._clients.pop(client.client_id, None)
        if c is not None:
            c.settings.close()

    def _on_click(self, event: viser.SceneNodePointerEvent, body: str) -> None:
        with self._clients_lock:
            c = self._clients.get(event.client_id)
        if c is None:
            return
        try:
            pick = self._scene.pick(event.ray_origin, event.ray_direction, fallback=body)
            link = self._hit_link(pick.body)
            intensity = str(c.controls.intensity.value)
            log.debug(
                "click by %s on %s: ray %s %s -> %s at %s",
                event.client_id,
                body,
                event.ray_origin,
                event.ray_direction,
                pick.body,
                pick.point,
            )
        except Exception:
            log.exception("click handling failed")
            return

        def hit() -> None:
            self._b.hit(link, intensity=intensity, point=pick.point, direction=pick.direction)

        j = next((j for j in self._b.joints if j.link == link), None)
        who = f"{link} (joint {j.name}, ID {j.id})" if j else link
        c.guard(f"Hit {who}, {intensity}", hit)

    def _hit_link(self, body: str) -> str:
        """The link name for a hit on `body`: itself if monitored (or unknown to
        the joint table, e.g. the pelvis), else the monitored ancestor it is fixed to."""
        if body in self._links:
            return body
        idx = int(self._body_link[self._scene.body_names.index(body)])
        return self._links[idx] if idx >= 0 else body

    # -- worker ----------------------------------------------------------------
    def _run(self) -> None:
        pose_dt = 1.0 / self.cfg.pose_hz
        panel_dt, plot_dt = 1.0 / self.cfg.panel_hz, 1.0 / self.cfg.plot_hz
        next_pose = next_panel = next_plot = next_follow = 0.0
        last_config: dict | None = None
        last_stop = last_rec = False
        last_motion: str | None = None
        while not self._stop.is_set():
            now = time.monotonic()
            f = self._safe(self._b.latest)
            if f is not None:
                self._safe(self._sample, f, now)
                if now >= next_pose:
                    next_pose = now + pose_dt
                    self._safe(self._draw, f, now)
                    self._safe(self._obstacles.draw, f, now)
                if now >= next_panel:
                    next_panel = now + panel_dt
                    self._safe(self._shared.update, f)
                    self._safe(self._refresh_logs, f)
                    self._safe(self._obstacles.update, f)
                    if self._replay is not None:
                        self._safe(self._replay.update, f)
                    if _recording_active(f) != last_rec:
                        last_rec = _recording_active(f)
                        self._safe(self._show_recording, last_rec)
                    if f.stop_latched != last_stop:
                        last_stop = f.stop_latched
                        self._safe(self._show_stop, last_stop)
                    if now >= next_follow:
                        next_follow = now + FOLLOW_DT
                        self._safe(self._follow_targets, f, now)
                    if f.motion != last_motion:  # started here, by the API or another view
                        last_motion = f.motion
                        self._safe(self._show_motion, last_motion)
                    if dict(f.config) != last_config:
                        last_config = dict(f.config)
                        self._safe(self._sync_clients, last_config)
                if now >= next_plot:
                    next_plot = now + plot_dt
                    self._safe(self._update_plots)
            # Sample frames at about the control rate so the plots keep short spikes.
            self._stop.wait(0.008)

    def _sample(self, f: ViewFrame, now: float) -> None:
        """Every frame the worker sees: plots' ring buffer and collision marks."""
        if f.cycle == self._last_cycle:
            return
        self._last_cycle = f.cycle
        self._shared.buffer.push(f)
        self._colorer.note(now, np.asarray(f.collision, bool) & ~np.asarray(f.planned, bool))
        self._colorer.note(now, np.asarray(self._watcher.new_joints(f.events), dtype=int))

    def _refresh_logs(self, f: ViewFrame) -> None:
        with self._clients_lock:
            logs = [c.log for c in self._clients.values() if c.log is not None and c.log.is_open]
        for log in logs:
            log.refresh(f.events, f.hits, f.contacts)

    def _update_plots(self) -> None:
        # One message group: a chart whose unit changes is re-created from its series and
        # axes, and must get its data with them.
        with self.server.atomic():
            self._shared.update_plots()

    def _draw(self, f: ViewFrame, now: float) -> None:
        held = np.isin(self._joint_names, list(f.held)) if f.held else None
        attention = f.attention if f.attention is not None else np.asarray(f.conditions.any(1))
        codes = self._colorer.states(now, attention, f.collision, f.planned, f.fault, held)
        body_codes = np.where(self._body_link >= 0, codes[np.maximum(self._body_link, 0)], -1)
        with self.server.atomic():
            self._scene.set_qpos(f.qpos)
            self._scene.set_codes(body_codes)
        if self._impacts_cleared:  # asked from a client's thread; the scene is drawn here
            self._impacts_cleared = False
            self._scene.clear_impacts()
        # "keep collision marks" keeps the impact points too, until "Clear marks".
        hold = math.inf if self._colorer.sticky else self.cfg.impact_hold
        self._scene.show_impacts(f.hits, now, hold)
        self._shared.show_marks(self._links, codes)

    def _show_stop(self, latched: bool) -> None:
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.controls.show_stop(latched)

    def _show_recording(self, active: bool) -> None:
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            if c.recording is not None:
                c.recording.show(active)

    def _follow_targets(self, f: ViewFrame, now: float) -> None:
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.controls.follow(f.q_des, now)

    def _show_motion(self, motion: str | None) -> None:
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.controls.show_motion(motion)

    def _sync_clients(self, config: dict) -> None:
        with self._clients_lock:
            clients = list(self._clients.values())
        for c in clients:
            c.settings.sync(config)
            c.controls.sync(config)

    @staticmethod
    def _safe(fn, *args):
        try:
            return fn(*args)
        except Exception:
            log.exception("viewer worker step %s failed", getattr(fn, "__name__", fn))
            return None


class _Marks:
    """What the control panel may do to the view's collision marks."""

    def __init__(self, viewer: Viewer) -> None:
        self._v = viewer

    @property
    def sticky(self) -> bool:
        return self._v._colorer.sticky

    def set_sticky(self, on: bool) -> None:
        self._v.keep_marks(on)

    def clear(self) -> None:
        self._v.clear_marks()

    def set_labels(self, on: bool) -> None:
        self._v.show_labels(on)


def _refuse_share(server: viser.ViserServer) -> None:
    """No public share tunnel, whatever a client asks for."""

    def refuse(*_a, **_k) -> None:
        log.warning("refused a viser share-link request")
        return None

    server.request_share_url = refuse  # type: ignore[method-assign]
    try:
        from viser import _messages

        server._websock_server.unregister_handler(_messages.ShareUrlRequest)
    except Exception:  # private API moved: the instance override above still refuses
        log.debug("could not unregister the share handler", exc_info=True)


def _recording_active(f: ViewFrame | None) -> bool:
    rec = None if f is None else f.health.get("recording")
    return bool(isinstance(rec, Mapping) and rec.get("active"))
