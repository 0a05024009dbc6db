"""Screenshot of the viewer on the paper's obstacle scenario, for the README and the docs.

    python scripts/viewer_screenshot.py [--out docs/images/viewer.png] [--time 21]
        [--robot asr2] [--zoom 11] [--width 1280] [--height 800]
        [--mode shared|present] [--presenter] [--panel]

Runs the closed loop headless to the given time, serves the viewer on a free local port,
opens it in headless Debian chromium through playwright and saves a PNG. `--mode present`
serves the presenter mode (the page watches; with `--presenter` it enters the passcode
first); `--panel` frames the velocity-space panel instead of the world.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from vompc_edu.viewer.headless import CHROMIUM, RENDERING, launch_chromium


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images/viewer.png"))
    parser.add_argument("--scenario", default="paper_obstacles")
    parser.add_argument("--time", type=float, default=27.0, help="simulated time [s]")
    parser.add_argument("--robot", default="asr2", help="robot whose overlays are drawn")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--chromium", default=str(CHROMIUM))
    parser.add_argument(
        "--zoom", type=float, default=11.0, help="width of the view [m]; 0: whole scenario"
    )
    parser.add_argument("--mode", default="shared", choices=("shared", "present"))
    parser.add_argument("--presenter", action="store_true", help="enter the passcode first")
    parser.add_argument("--panel", action="store_true", help="frame the velocity-space panel")
    args = parser.parse_args(argv)

    from playwright.sync_api import sync_playwright

    from vompc_edu.scenario import load_scenario
    from vompc_edu.viewer import SessionHub, ViewerApp, make_server

    if not Path(args.chromium).exists():
        print(f"viewer_screenshot: {args.chromium} not found", file=sys.stderr)
        return 2
    server = make_server("127.0.0.1", 0)
    try:
        hub = None
        if args.mode == "present":
            hub = SessionHub(server, load_scenario(args.scenario), mode="present")
            app = hub.app
        else:
            app = ViewerApp(server, args.scenario)
        names = [r.name for r in app.scenario.robots]
        if args.robot in names:
            app.gui.robot.value = args.robot
        steps = round(args.time / app.sim.dt)
        for _ in range(steps):
            app.request("step")
            app.tick()
        app.tick()
        url = f"http://127.0.0.1:{server.get_port()}/"
        with sync_playwright() as p:
            browser = launch_chromium(p, args.chromium)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(url)
            page.get_by_text("Readouts").first.wait_for(timeout=30_000)
            time.sleep(1.0)
            if hub is not None:
                hub.tick()  # the per-page locks of a watching page
            if hub is not None and args.presenter:
                code = page.get_by_text("Passcode", exact=True).locator(
                    "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
                )
                code.locator("input").first.fill(hub.passcode)
                page.get_by_text("Become presenter", exact=True).click()
                page.get_by_text("Presenting", exact=False).first.wait_for(timeout=10_000)
            if args.panel:
                for client in server.get_clients().values():
                    position, look_at = app.camera_pose(client, app.scene.vspace.bounds())
                    client.camera.position = position
                    client.camera.look_at = look_at
            elif args.zoom > 0:
                # closer than the default whole-scenario view, around the selected robot
                i = app.options.selected
                x, y = app.sim.model.position(app.sim.states[i])
                half = args.zoom / 2
                bounds = (x - half, y - 0.62 * half, x + half, y + 0.62 * half)
                for client in server.get_clients().values():
                    position, look_at = app.camera_pose(client, bounds)
                    client.camera.position = position
                    client.camera.look_at = look_at
            # the software-rendering notice of headless chromium is not part of the viewer
            time.sleep(0.3)
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()
            page.evaluate(RENDERING)
            time.sleep(0.8)  # the scene fades in
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        server.stop()
    print(f"viewer_screenshot: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
