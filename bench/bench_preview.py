"""Preview page benchmark: first render with its assets, in headless Debian Chromium on 127.0.0.1.

    .venv/bin/python bench/bench_preview.py [--runs 5] [--clip walk_normal_001.bvh] [--json FILE]

A server is started here (stopped at the end) with one session holding the clip. Each run opens
`/#clip=<id>` in a browser whose session token is already in sessionStorage, and reads, in ms
since navigation start (the page's own performance.now()):
  - shell: DOMContentLoaded of the document (its module scripts and three.js loaded and run);
  - first frame: the first WebGL frame with the clip's skeleton drawn (three.js, the BVH in the
    rotations layout, the analysis, the timeline), the figure the target is about: < 1000 ms.
"Cold" runs use a fresh browser profile (empty HTTP cache) each; "warm" runs reload in the same
browser. The outside network is cut as in the browser tests. Needs chromium, chromium-driver and
selenium; loopback only, a bounded number of page loads.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "service" / "e2e"))

from browser_support import missing_browser, start_chromium, wait_for  # noqa: E402
from e2e_support import Server, upload  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "bandai"
TARGET_MS = 1000.0


def one_load(driver, url: str, session: dict, clip_id: str) -> dict:
    driver.get(url + "/static/preview/preview.css")  # same origin, to put the session in sessionStorage
    driver.execute_script("sessionStorage.setItem('locomotion.session', arguments[0])", json.dumps(session))
    driver.get(f"{url}/#clip={clip_id}")
    first = wait_for(driver, "const p = window.preview && window.preview.state.player; "
                             "return p && p.firstFrameAt && p.jointCount ? p.firstFrameAt : null", timeout=30,
                     interval=0.01)
    shell = driver.execute_script("return performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd")
    requests = driver.execute_script("return performance.getEntriesByType('resource').length")
    return {"first_frame_ms": round(float(first), 1), "shell_ms": round(float(shell), 1), "requests": requests}


def summary(runs: list[dict], key: str) -> dict:
    values = [run[key] for run in runs]
    return {"median": round(statistics.median(values), 1), "max": round(max(values), 1), "runs": values}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--clip", default="walk_normal_001.bvh")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    reason = missing_browser()
    if reason:
        print(f"bench_preview: skipped: {reason}")
        return 0
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        server = Server(folder / "data", {"LOCOMOTION_EXAMPLES": "false", "LOCOMOTION_WORKERS": "1"}).start()
        try:
            answer = httpx.post(f"{server.url}/v1/sessions", params={"examples": "false"}, timeout=30).json()
            session = {"id": answer["id"], "token": answer["token"]}
            client = server.client(answer["token"])
            clip = upload(client, session["id"], SHARED / args.clip)
            # The first rotations download converts the clip once (then it is kept): pay that outside the runs
            # and report it on its own.
            converted = client.get(f"/v1/sessions/{session['id']}/clips/{clip['id']}/bvh",
                                   params={"layout": "rotations"})
            convert_ms = converted.elapsed.total_seconds() * 1000
            cold = []
            for run in range(args.runs):
                driver = start_chromium(folder / f"profile-{run}")
                try:
                    cold.append(one_load(driver, server.url, session, clip["id"]))
                finally:
                    driver.quit()
            driver = start_chromium(folder / "profile-warm")
            try:
                one_load(driver, server.url, session, clip["id"])
                warm = [one_load(driver, server.url, session, clip["id"]) for _ in range(args.runs)]
            finally:
                driver.quit()
        finally:
            server.stop()
    result = {"clip": args.clip, "frames": clip["frames"], "joints": clip["joints"],
              "first_rotations_download_ms": round(convert_ms, 1),
              "cold": {"first_frame_ms": summary(cold, "first_frame_ms"), "shell_ms": summary(cold, "shell_ms"),
                       "requests": cold[0]["requests"]},
              "warm": {"first_frame_ms": summary(warm, "first_frame_ms"), "shell_ms": summary(warm, "shell_ms")},
              "target_ms": TARGET_MS}
    print(f"preview page, {args.clip} ({clip['frames']} frames, {clip['joints']} joints), loopback:")
    print(f"  cold cache: first frame median {result['cold']['first_frame_ms']['median']} ms, max "
          f"{result['cold']['first_frame_ms']['max']} ms (shell {result['cold']['shell_ms']['median']} ms, "
          f"{result['cold']['requests']} requests)")
    print(f"  warm cache: first frame median {result['warm']['first_frame_ms']['median']} ms, max "
          f"{result['warm']['first_frame_ms']['max']} ms")
    print(f"  first rotations-layout download (conversion, once per clip): {result['first_rotations_download_ms']} ms")
    verdict = "meets" if result["cold"]["first_frame_ms"]["max"] < TARGET_MS else "MISSES"
    print(f"  target: first render < {TARGET_MS:.0f} ms: {verdict} it (cold max)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
