"""`hairfit studio`: the animator's workbench in the browser, on viser (architecture.md, "The studio").

One page: the drawn frame with its segmentation overlay stands in the 3D scene behind the
fitted hairstyle, placed so that from the drawing's camera ("View from drawing") it lies
under the render as an onion skin, and a click on it is a click on the drawing's pixels
(face, select, merge, split). The side panel holds the timeline, the fit (progress, the
per-bundle loss live, cancel), the thesis' per-lock parameters and the export. All state
lives in a `StudioSession`, which writes every change to disk at once.
"""

from __future__ import annotations

import functools
import threading
import time
import traceback

import numpy as np

from fit.errors import HairfitError
from fit.studio.session import StudioSession

VIEW_DISTANCE = 40.0
"""How far (world units) the page's camera stands from the head in the drawing's view: far
enough that its perspective is near the file's orthographic camera."""
VIEW_FILL = 0.9
"""The share of the 3D view's height the drawn frame fills in the drawing's view."""
HAIR_COLOUR = (92, 64, 51)
HEAD_COLOUR = (245, 222, 200)
MAX_RATIO_SLIDERS = 4
CLICK_MODES = ("set the face", "select a lock", "merge two locks", "split a lock")
DRAFT = "draft (fast)"
FULL = "full"


def draft_settings():
    """A quick first look: coarser stages and fewer steps than `HAIRSTYLE_SETTINGS`."""
    import dataclasses

    from fit.solving.hairstyle import HAIRSTYLE_SETTINGS
    from fit.solving.settings import Stage

    return dataclasses.replace(
        HAIRSTYLE_SETTINGS, stages=(Stage(96, 0.3, 30), Stage(160, 0.02, 60)), starts=((0.0, 0.0),)
    )


def lock_colours(kf) -> dict[str, tuple[int, int, int]]:
    from fit.solving.hairstyle import PALETTE

    out, locks = {}, 0
    for b in kf.bundles:
        if b.kind == "cap":
            out[b.name] = (150, 150, 150)
        else:
            out[b.name] = tuple(int(255 * c) for c in PALETTE[locks % len(PALETTE)])
            locks += 1
    return out


def _locks(n: int) -> str:
    return f"{n} lock" if n == 1 else f"{n} locks"


class Studio:
    """The viser server and its page over one `StudioSession`."""

    def __init__(self, session: StudioSession, host: str = "127.0.0.1", port: int = 8080):
        import viser

        self.session = session
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+y")
        self.frame = 0
        self.selected: str | None = None
        self.pending: list = []  # clicks of a merge or split waiting for their second
        self.meshes: dict[str, object] = {}
        self.loss: list[float] = []
        self.cancel = threading.Event()
        self.fitting: threading.Thread | None = None
        self._syncing = False
        self._viewed: bytes | None = None
        self._build_panel()
        self.server.on_client_connect(self._on_connect)
        self.refresh()

    @property
    def address(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def stop(self) -> None:
        self.cancel.set()
        self.server.stop()

    # ------------------------------------------------------------------ messages

    def say(self, text: str, error: bool = False) -> None:
        self.status.content = ("**Error:** " if error else "") + text
        if error:
            for client in self.server.get_clients().values():
                client.add_notification("hairfit", text, color="red", auto_close_seconds=12)

    def guarded(self, fn):
        """A callback that reports a refusal in the page instead of dying in a thread."""

        @functools.wraps(fn)
        def run(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except HairfitError as e:
                self.say(str(e), error=True)
            except Exception as e:  # a bug: keep the page alive, show what happened
                traceback.print_exc()
                self.say(f"{type(e).__name__}: {e}", error=True)

        return run

    # ------------------------------------------------------------------ the panel

    def _build_panel(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False)
        gui.add_markdown(f"**hairfit studio** — `{self.session.root}`")
        self.status = gui.add_markdown("Click the face on the drawing to segment it.")
        g = self.guarded

        with gui.add_folder("Frame"):
            self.timeline = gui.add_slider("Frame", 0, 1, 1, 0, disabled=True)
            self.timeline.on_update(g(lambda _: self._set_frame(int(self.timeline.value))))
            self.upload = gui.add_upload_button("Upload a frame", mime_type="image/*")
            self.upload.on_upload(g(self._on_upload))
            self.path = gui.add_text("Frame path", "", hint="a file in the studio's folder")
            gui.add_button("Open the frame").on_click(g(lambda _: self._open(self.path.value)))
            self.click_mode = gui.add_dropdown(
                "Click sets", CLICK_MODES, initial_value=CLICK_MODES[0]
            )
            self.click_mode.on_update(g(lambda _: self._clear_pending()))
            self.children = gui.add_number("Children", 1, min=1, max=8, step=1)
            self.set_children_button = gui.add_button("Set the lock's children")
            self.set_children_button.on_click(g(lambda _: self._set_children()))
            gui.add_button("Undo the last edit").on_click(g(lambda _: self._undo()))
            self.locks_text = gui.add_markdown("")
        with gui.add_folder("Fit"):
            self.quality = gui.add_dropdown("Quality", (DRAFT, FULL), initial_value=DRAFT)
            gui.add_button("Fit this frame").on_click(g(lambda _: self._start_fit(False)))
            gui.add_button("Fit the sequence").on_click(g(lambda _: self._start_fit(True)))
            gui.add_button("Cancel the fit", color="red").on_click(g(lambda _: self.cancel.set()))
            self.progress = gui.add_progress_bar(0.0)
            import viser.uplot as up

            self.loss_plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1)),
                (up.Series(label="bundle"), up.Series(label="1 − IoU", stroke="red", width=2)),
                title="loss per bundle fitted",
                scales={"x": {"time": False}},
                aspect=2.0,
            )
        with gui.add_folder("Lock"):
            self.bundle_pick = gui.add_dropdown("Bundle", ("—",), initial_value="—")
            self.bundle_pick.on_update(g(lambda _: self._select(self.bundle_pick.value)))
            self.u = gui.add_slider("u (split)", 0.0, 1.0, 0.01, 0.5)
            self.u.on_update(g(lambda _: self._edit("u", self.u.value)))
            self.beta = gui.add_slider("β (split axis)", -3.14, 3.14, 0.01, 0.0)
            self.beta.on_update(g(lambda _: self._edit("beta", self.beta.value)))
            self.ratios = []
            for j in range(MAX_RATIO_SLIDERS):
                s = gui.add_slider(f"f{j + 1}", 0.02, 0.98, 0.01, 0.5, visible=False)
                s.on_update(g(functools.partial(lambda j, _: self._edit_ratio(j), j)))
                self.ratios.append(s)
            self.point_index = gui.add_slider("Control point", 0, 1, 1, 0)
            self.point_index.on_update(g(lambda _: self._sync_lock()))
            self.point = gui.add_vector3("Point (x, y, z)", (0.0, 0.0, 0.0), step=0.01)
            self.point.on_update(g(lambda _: self._edit_point()))
        with gui.add_folder("View"):
            gui.add_button("View from the drawing").on_click(
                lambda e: e.client and self.view_from_drawing(e.client)
            )
            self.per_lock = gui.add_checkbox("A colour per lock", True)
            self.per_lock.on_update(g(lambda _: self._draw_meshes()))
            self.show_head = gui.add_checkbox("Show the head", True)
            self.show_head.on_update(g(lambda _: self._draw_meshes()))
            self.onion = gui.add_slider("Onion skin", 0.0, 1.0, 0.05, 0.6)
            self.onion.on_update(g(lambda _: self._draw_frame()))
        with gui.add_folder("Export"):
            for label, kind in (("Keyframes JSON", "json"), ("GLB", "glb"), ("OBJ (zip)", "obj"),
                                ("Overlay sheet", "sheet"), ("Turntable GIF", "turntable")):  # fmt: skip
                gui.add_button(f"Export {label}").on_click(
                    g(functools.partial(lambda kind, e: self._export(kind, e.client), kind))
                )

    def _on_connect(self, client) -> None:
        self.view_from_drawing(client)

    # ------------------------------------------------------------------ the scene

    def camera(self):
        """The drawing's camera: the keyframe file's, or a fit's default before any fit."""
        kf = self.session.keyframes
        if kf is not None:
            return kf.camera, kf.head
        from fit.solving.init import frame_camera

        if not self.session.frames:
            return None, None
        h, w = self.session.image(self.frame).shape[:2]
        return frame_camera((h, w), (w / 2, h / 2)), None

    def _plane(self):
        """The drawn frame in the scene: `(centre (3,), size (w, h), drawing px per scene
        unit, the head's z)`. It stands behind the head, grown so that from the page's
        camera (`view_from_drawing`) it covers what the file's camera sees at the head."""
        camera, head = self.camera()
        w, h = camera.image_size
        s = float(camera.matrix[0, 0])
        ox, oy = float(camera.matrix[0, 3]), float(camera.matrix[1, 3])
        z_head = float(head.center[2]) if head is not None else 0.0
        reach = float(max(head.radii)) if head is not None else 0.3 * h / s
        z_img = z_head - 2.5 * reach
        grow = (VIEW_DISTANCE + z_head - z_img) / VIEW_DISTANCE
        centre = np.array([(w / 2 - ox) / s, (oy - h / 2) / s, z_img])
        return centre, (w / s * grow, h / s * grow), s / grow, z_head

    def view_from_drawing(self, client) -> None:
        if not self.session.frames:
            return
        centre, size, _, z_head = self._plane()
        half = size[1] / 2 / ((VIEW_DISTANCE + z_head - centre[2]) / VIEW_DISTANCE)
        with client.atomic():
            client.camera.up_direction = (0.0, 1.0, 0.0)
            client.camera.position = (centre[0], centre[1], z_head + VIEW_DISTANCE)
            client.camera.look_at = (centre[0], centre[1], z_head)
            client.camera.fov = float(2 * np.arctan(half / VIEW_FILL / VIEW_DISTANCE))

    def refresh(self) -> None:
        n = len(self.session.frames)
        camera = self.camera()[0] if n else None
        key = None if camera is None else camera.matrix.tobytes()
        if key != self._viewed:  # the drawing's camera changed (a first fit): view it anew
            self._viewed = key
            for client in self.server.get_clients().values():
                self.view_from_drawing(client)
        with self.server.atomic():
            self._syncing = True
            try:
                self.timeline.disabled = n < 2
                self.timeline.max = max(1, n - 1)
                self.frame = min(self.frame, max(0, n - 1))
                names = (
                    [b.name for b in self.session.keyframes.bundles]
                    if self.session.keyframes
                    else []
                )
                self.bundle_pick.options = tuple(names) or ("—",)
                if self.selected not in names:
                    self.selected = self._default_bundle()
                self.bundle_pick.value = self.selected or "—"
            finally:
                self._syncing = False
            self._draw_frame()
            self._draw_meshes()
            self._sync_lock()

    def _default_bundle(self) -> str | None:
        """The lock with the most children (the one whose split there is most to edit)."""
        kf = self.session.keyframes
        if kf is None or not kf.bundles:
            return None
        return max(kf.bundles, key=lambda b: (b.kind == "lock", b.topology.children)).name

    def _draw_frame(self) -> None:
        if not self.session.frames:
            return
        from fit.extraction.segment import draw_overlay

        rgb = self.session.image(self.frame)
        hs = None
        if self.session.face is not None:  # segmented once a face was clicked (cached)
            try:
                hs = self.session.segmentation(self.frame)
            except HairfitError as e:
                self.say(f"frame {self.frame}: {e}", error=True)
        picture = draw_overlay(rgb, hs) if hs is not None else rgb
        fade = float(self.onion.value)
        picture = np.round(255 - fade * (255 - picture.astype(np.float32))).astype(np.uint8)
        centre, size, _, _ = self._plane()
        handle = self.server.scene.add_image(  # viser's image rows run up its +y
            "/drawing", np.ascontiguousarray(picture[::-1]), size[0], size[1], position=tuple(centre), format="png",
            cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        handle.on_click(self.guarded(self._on_drawing_click))
        if hs is not None:
            self.locks_text.content = self._locks_summary(hs)

    def _locks_summary(self, hs) -> str:
        locks = [r for r in hs.regions if r.kind == "lock"]
        rows = [f"**{_locks(len(locks))} found** (and {len(hs.regions) - len(locks)} cap)", ""]
        rows += ["| label | depth | children |", "|---|---|---|"]
        rows += [f"| {r.label}{' (cap)' if r.kind == 'cap' else ''} | {r.depth} | {r.children} |"
                 for r in hs.regions]  # fmt: skip
        return "\n".join(rows)

    def _draw_meshes(self) -> None:
        kf = self.session.keyframes
        scene = self.server.scene
        if kf is None:
            for handle in self.meshes.values():
                handle.remove()  # type: ignore[attr-defined]
            self.meshes = {}
            return
        from fit.rendering.animation import meshes_at

        colours = lock_colours(kf)
        gone = set(self.meshes) - {b.name for b in kf.bundles}
        for name in gone:
            self.meshes.pop(name).remove()  # type: ignore[attr-defined]
        for b, m in zip(kf.bundles, meshes_at(kf, float(self.frame)), strict=True):
            colour = colours[b.name] if self.per_lock.value else HAIR_COLOUR
            self.meshes[b.name] = scene.add_mesh_simple(
                f"/hair/{b.name}", np.asarray(m.vertices, np.float32), np.asarray(m.faces),
                color=colour, material="toon3", side="double",
            )  # fmt: skip
        if kf.head is not None:
            scene.add_icosphere("/head", 1.0, color=HEAD_COLOUR, subdivisions=4, opacity=0.45,
                                scale=tuple(kf.head.radii), position=tuple(kf.head.center),
                                visible=bool(self.show_head.value))  # fmt: skip

    def update_bundle_mesh(self, bundle, keyframe) -> None:
        """Re-render one bundle after an edit: the model's mesh, then the viewer's vertices."""
        from fit.solving.head import bundle_mesh

        vertices, _ = bundle_mesh(bundle, keyframe)
        handle = self.meshes.get(bundle.name)
        if handle is not None:
            handle.vertices = vertices.astype(np.float32)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ frames and clicks

    def _set_frame(self, k: int) -> None:
        if self._syncing:
            return
        self.frame = k
        self._clear_pending()
        self._draw_frame()
        self._draw_meshes()
        self._sync_lock()

    def _on_upload(self, event) -> None:
        f = event.target.value
        k = self.session.upload(f.name, f.content)
        self.say(f"added {f.name} as frame {k}")
        self.frame = k
        self.refresh()

    def _open(self, path: str) -> None:
        k = self.session.add_frame(path.strip())
        self.say(f"opened {path.strip()} as frame {k}")
        self.frame = k
        self.refresh()

    def pixel_of(self, ray_origin, ray_direction) -> tuple[float, float]:
        """The drawing's pixel a click ray hits."""
        centre, _, px_per_unit, _ = self._plane()
        o, d = np.asarray(ray_origin, float), np.asarray(ray_direction, float)
        if abs(d[2]) < 1e-9:
            raise HairfitError("the click does not reach the drawing: view it from the front")
        p = o + (centre[2] - o[2]) / d[2] * d
        w, h = self.camera()[0].image_size
        return (float((p[0] - centre[0]) * px_per_unit + w / 2),
                float(h / 2 - (p[1] - centre[1]) * px_per_unit))  # fmt: skip

    def _on_drawing_click(self, event) -> None:
        x, y = self.pixel_of(event.ray_origin, event.ray_direction)
        self.click(x, y)

    def click(self, x: float, y: float) -> None:
        """A click on the drawing at pixel `(x, y)`, as the click mode says."""
        mode = self.click_mode.value
        if mode == CLICK_MODES[0]:
            self.say(f"segmenting with the face at ({x:.0f}, {y:.0f})…")
            self.session.set_face(x, y, self.frame)
            self._draw_frame()
            hs = self.session.segmentation(self.frame)
            locks = sum(r.kind == "lock" for r in hs.regions)
            self.say(f"{_locks(locks)} found on frame {self.frame}. Press fit, or fix them first.")
            self.click_mode.value = CLICK_MODES[1]
            return
        hs = self.session.segmentation(self.frame)
        region = hs.region_at(x, y)
        if mode == CLICK_MODES[1]:
            if region is None:
                raise HairfitError(f"({x:.0f}, {y:.0f}) is not on the hair")
            self.children.value = max(1, region.children)
            name = self.session.lock_of_label.get(self.frame, {}).get(region.label)
            if name:
                self._select(name)
            self.say(f"region {region.label} ({region.kind}, depth {region.depth})"
                     + (f" = bundle {name}" if name else ""))  # fmt: skip
            self.pending = [region.label]
        elif mode == CLICK_MODES[2]:
            if region is None:
                raise HairfitError(f"({x:.0f}, {y:.0f}) is not on the hair")
            self.pending.append(region.label)
            if len(self.pending) < 2:
                self.say(f"merge: region {region.label}, now click the other lock")
                return
            a, b = self.pending[-2:]
            self.pending = []
            self.session.edit(self.frame, {"op": "merge", "a": a, "b": b})
            self.say(f"merged regions {a} and {b}")
            self._draw_frame()
        else:
            self.pending.append((x, y))
            if len(self.pending) == 1:
                self.say("split: click the other end of the cut")
                return
            p0, p1 = self.pending
            self.pending = []
            mid = hs.region_at((p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2)
            if mid is None:
                raise HairfitError("the cut's middle is not on the hair: cut across one lock")
            self.session.edit(self.frame, {"op": "split", "label": mid.label, "line": [p0, p1]})
            self.say(f"split region {mid.label} in two")
            self._draw_frame()

    def _clear_pending(self) -> None:
        self.pending = []

    def _set_children(self) -> None:
        if len(self.pending) != 1 or not isinstance(self.pending[0], int):
            raise HairfitError("select a lock first (click sets: select a lock)")
        label = self.pending[0]
        self.session.edit(self.frame, {"op": "children", "label": label,
                                       "children": int(self.children.value)})  # fmt: skip
        self.say(f"region {label} now has {int(self.children.value)} children")
        self._draw_frame()

    def _undo(self) -> None:
        self.session.undo_edit(self.frame)
        self.say("undone")
        self._draw_frame()

    # ------------------------------------------------------------------ fitting

    def _start_fit(self, sequence: bool) -> None:
        if self.fitting is not None and self.fitting.is_alive():
            raise HairfitError("a fit is running: cancel it first")
        if self.session.face is None:
            raise HairfitError("click the face on the drawing first")
        self.cancel.clear()
        last = len(self.session.frames) - 1 if sequence else self.frame
        first = 0 if sequence else self.frame
        settings = draft_settings() if self.quality.value == DRAFT else None
        self.loss = []
        self.progress.value = 0.0
        self.fitting = threading.Thread(
            target=self.guarded(self._fit), args=(first, last, settings), daemon=True
        )
        self.fitting.start()

    def _fit(self, first: int, last: int, settings) -> None:
        t0 = time.perf_counter()
        frames = last - first + 1
        self.say(f"fitting frames {first}–{last}…" if frames > 1 else f"fitting frame {last}…")

        def on_lock(k, j, n, loss):
            self.loss.append(loss)
            x = np.arange(1, len(self.loss) + 1, dtype=np.float64)
            self.loss_plot.data = (x, np.asarray(self.loss))
            self.progress.value = 100.0 * ((k - first) + (j + 1) / n) / frames

        def on_frame(report):
            self.frame = int(report.keyframe)
            self.refresh()

        result = self.session.fit(first, last, settings=settings, cancel=self.cancel,
                                  on_lock=on_lock, on_frame=on_frame)  # fmt: skip
        self.refresh()
        if result is None:
            self.say(
                f"fit cancelled; {len(self.session.keyframes.frames) if self.session.keyframes else 0} frame(s) kept"
            )
            return
        r = result.reports[-1]
        self.progress.value = 100.0
        self.say(f"fitted {len(result.reports)} frame(s) in {time.perf_counter() - t0:.0f} s; "
                 f"hair IoU {r.hair_iou:.3f} on frame {int(r.keyframe)}")  # fmt: skip

    # ------------------------------------------------------------------ editing

    def _select(self, name: str) -> None:
        if self._syncing or name == "—":
            return
        self.selected = name
        self._syncing = True
        try:
            self.bundle_pick.value = name
        finally:
            self._syncing = False
        self._sync_lock()

    def _sync_lock(self) -> None:
        """The lock sliders show the selected bundle's keyframe at this frame."""
        kf = self.session.keyframes
        if kf is None or self.selected is None:
            return
        try:
            b = self.session.bundle(self.selected)
            k = self.session.keyframe(self.selected, float(self.frame))
        except HairfitError:
            return
        self._syncing = True
        try:
            self.u.value = float(k.u)
            self.beta.value = float(np.clip(k.beta, -3.14, 3.14))
            q = b.topology.children
            for j, s in enumerate(self.ratios):
                s.visible = j < q and q > 1
                if j < q:
                    s.value = float(k.ratios[j])
            n = len(k.control_points)
            self.point_index.max = max(1, n - 1)
            i = min(int(self.point_index.value), n - 1)
            self.point.value = tuple(float(v) for v in k.control_points[i])
        finally:
            self._syncing = False

    def edit(self, parameter: str, value, index: int = 0) -> None:
        """Edit the selected bundle's keyframe at this frame, re-render it, and save."""
        if self.fitting is not None and self.fitting.is_alive():
            raise HairfitError("a fit is running: wait for it or cancel it")
        if self.selected is None:
            raise HairfitError("nothing fitted yet: press fit first")
        bundle, keyframe = self.session.set_parameter(
            self.selected, float(self.frame), parameter, value, index
        )
        self.update_bundle_mesh(bundle, keyframe)

    def _edit(self, parameter: str, value) -> None:
        if not self._syncing:
            self.edit(parameter, value)

    def _edit_ratio(self, j: int) -> None:
        if self._syncing:
            return
        self.edit("ratio", self.ratios[j].value, j)
        self._sync_lock()

    def _edit_point(self) -> None:
        if not self._syncing:
            self.edit("control_point", self.point.value, int(self.point_index.value))

    # ------------------------------------------------------------------ export

    def _export(self, kind: str, client) -> None:
        files = self.session.export(kind, self.frame)
        shown = files[0]
        if client is not None:
            client.send_file_download(shown.name, shown.read_bytes(), save_immediately=True)
        self.say(f"wrote {', '.join(self.session.relative(f) for f in files[:3])}"
                 + (f" and {len(files) - 3} more" if len(files) > 3 else ""))  # fmt: skip


def serve(frames, *, root=".", out="hairstyle.json", host="127.0.0.1", port=8080,
          on_ready=None) -> None:  # fmt: skip
    """Start the studio and serve until interrupted."""
    session = StudioSession(root, frames, out)
    studio = Studio(session, host=host, port=port)
    if on_ready is not None:
        on_ready(studio)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        studio.stop()
