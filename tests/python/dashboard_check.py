#!/usr/bin/env python3
"""Looks at the live dashboard in a real browser: headless Chromium (software WebGL through
SwiftShader) driven over the DevTools protocol.

It waits until the scene has streamed (buildings and a UAV on screen), saves a screenshot,
waits, saves a second, and prints a JSON report:
  blank         the first shot has too few distinct colours to be a rendered scene
  building_px   pixels whose colour is a building colour of the scene (shaded: a multiple of it)
                and no other kind's
  uav_px        pixels of the UAV marker's magenta, in each shot
  uav_moved_px  how far the UAV marker's centroid moved between the shots
Exit status 0 when every check holds: not blank, buildings drawn, a UAV in both shots, and it
moved.

    dashboard_check.py --url http://127.0.0.1:8080 --connect tcp/127.0.0.1:7447 --scene 2 \
        --out DIR
"""

import argparse
import base64
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

import numpy as np
import zenoh
from openvln_dashboard.bus import session_config
from PIL import Image
from websockets.sync.client import connect as ws_connect

WIDTH, HEIGHT = 1280, 800
# The 3-D view's part of a shot: left of the control panel (which shows camera images).
SCENE_COLUMNS = slice(0, int(WIDTH * 0.66))


def log(msg):
    print(f"dashboard_check: {msg}", file=sys.stderr, flush=True)


class Browser:
    """A headless Chromium with one page, spoken to over CDP."""

    def __init__(self, binary):
        self.profile = tempfile.mkdtemp(prefix="openvln-chromium-")
        self.proc = subprocess.Popen(
            [
                binary, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                "--disable-quic", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--mute-audio",
                f"--window-size={WIDTH},{HEIGHT}", f"--user-data-dir={self.profile}",
                "--remote-debugging-port=0", "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = os.path.join(self.profile, "DevToolsActivePort")
        deadline = time.monotonic() + 60
        while not (os.path.exists(port_file) and open(port_file).read().count("\n") >= 1):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                raise SystemExit("dashboard_check: Chromium did not open its DevTools port")
            time.sleep(0.2)
        port = int(open(port_file).read().split("\n")[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        self.ws = ws_connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=30)
        self.next_id = 0

    def call(self, method, timeout=120, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self):
        data = self.call("Page.captureScreenshot", format="png")["data"]
        return Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB")

    def close(self):
        try:
            self.ws.close()
        except Exception:
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


def scene_part(img):
    return np.asarray(img)[:, SCENE_COLUMNS]


def scene_colours(connect, scene):
    """(building colours, colours of every other kind) of the scene, from its simulator."""
    with zenoh.open(session_config([connect])) as session:
        for reply in session.get(f"openvln/scene/{scene}", payload=b"{}",
                                 encoding=zenoh.Encoding.APPLICATION_JSON, timeout=30.0):
            if reply.ok is not None:
                g = json.loads(reply.ok.payload.to_bytes())
                break
        else:
            raise SystemExit(f"dashboard_check: no geometry for scene {scene}")
    building = {tuple(p["color"]) for p in g["primitives"] if p["kind"] == "building"}
    other = {tuple(p["color"]) for p in g["primitives"] if p["kind"] != "building"}
    return building, other


def shade_match(pixels, colours, tol=10.0):
    """Pixels (N, 3) equal to k * c, k in [0.3, 1.4], within `tol` per channel, for a c in
    `colours`: a colour under some light."""
    out = np.zeros(len(pixels), bool)
    for c in colours:
        c = np.asarray(c, float)
        k = pixels @ c / (c @ c)
        err = np.abs(pixels - k[:, None] * c).max(axis=1)
        out |= (k >= 0.3) & (k <= 1.4) & (err <= tol)
    return out


def chromatic(colours):
    """Colours far from grey: greys also match the page's background and grid."""
    return [c for c in colours if max(c) - min(c) >= 25]


def uav_mask(img):
    a = scene_part(img).astype(float)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return (r > 90) & (b > 90) & (g < 0.35 * np.minimum(r, b)) & (np.abs(r - b) < 0.3 * np.maximum(r, b))


def building_pixels(img, building, other):
    px = scene_part(img).astype(float).reshape(-1, 3)
    # Only colours no other kind shares (shaded): a match is then a building.
    own = [c for c in chromatic(building) if not shade_match(np.array([c], float), other, 6.0)[0]]
    if not own:
        return 0, 0
    return int((shade_match(px, own) & ~shade_match(px, other)).sum()), len(own)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--connect", required=True)
    ap.add_argument("--scene", type=int, required=True, help="the scene the episodes fly in")
    ap.add_argument("--out", required=True)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    ap.add_argument("--wait-s", type=float, default=180.0, help="longest wait for the scene")
    ap.add_argument("--gap-s", type=float, default=8.0, help="between the two screenshots")
    ap.add_argument("--min-building-px", type=int, default=500)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    building, other = scene_colours(args.connect, args.scene)
    browser = Browser(args.chromium)
    report = {}
    try:
        browser.call("Page.enable")
        browser.call("Page.navigate", url=args.url)
        start, shots = time.monotonic(), []
        while True:
            time.sleep(2.0)
            img = browser.screenshot()
            uav = uav_mask(img)
            bpx, _ = building_pixels(img, building, other)
            log(f"{time.monotonic() - start:.0f} s: {bpx} building px, {int(uav.sum())} UAV px")
            if bpx >= args.min_building_px and uav.sum() > 0:
                shots.append(img)
                break
            if time.monotonic() - start > args.wait_s:
                img.save(os.path.join(args.out, "timeout.png"))
                break
        if shots:
            time.sleep(args.gap_s)
            shots.append(browser.screenshot())
    finally:
        browser.close()
    for i, img in enumerate(shots):
        img.save(os.path.join(args.out, f"shot{i + 1}.png"))
    if not shots:
        report["error"] = f"the scene did not stream within {args.wait_s} s"
        print(json.dumps(report))
        return 1
    first = scene_part(shots[0])
    colours = len(np.unique(first.reshape(-1, 3), axis=0))
    masks = [uav_mask(s) for s in shots]
    centroids = [np.argwhere(m).mean(axis=0) if m.any() else None for m in masks]
    moved = (float(np.linalg.norm(centroids[0] - centroids[1]))
             if all(c is not None for c in centroids) else None)
    bpx, own = building_pixels(shots[0], building, other)
    report = {
        "distinct_colours": colours,
        "blank": colours < 64 or float(first.std()) < 8.0,
        "building_px": bpx,
        "building_colours_checked": own,
        "uav_px": [int(m.sum()) for m in masks],
        "uav_moved_px": moved,
        "seconds_to_scene": round(time.monotonic() - start, 1),
    }
    ok = (not report["blank"] and bpx >= args.min_building_px
          and all(n > 0 for n in report["uav_px"]) and moved is not None and moved >= 2.0)
    report["ok"] = ok
    print(json.dumps(report))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
