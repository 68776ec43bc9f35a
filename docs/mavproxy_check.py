"""MAVProxy against ``plume-pilot sitl``, headless: load and list a mission, a fence and the
rally points, then fly the mission in the flavour's mission mode, on either flavour.

    python docs/mavproxy_check.py px4 OUT_DIR [--mavproxy PATH]

MAVProxy (``pip install mavproxy``, not a project dependency) gets its commands on stdin; every
step waits for the line MAVProxy prints when it is done (a condition with a timeout, never a
fixed sleep). The SITL runs free at 2x on a free loopback port; its truth file and MAVProxy's
output (``mavproxy.out``) go to OUT_DIR. Exit 0 when every step saw its line and the truth
records the mission finished and the vehicle disarmed on the ground; 1 otherwise.
"""

from __future__ import annotations

import argparse
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from plume_pilot.demo import DEMO_SCENARIO  # noqa: E402
from sim.sitl.process import SitlProcess, read_truth  # noqa: E402

# QGC WPL 110 at the demo scenario's home (47.397742, 8.545594; the vehicle starts 15 m east).
# ArduPilot's item 0 is home (replaced by the vehicle's); PX4 flies every item, so its mission
# starts with the take-off.
MISSIONS = {
    "ardupilot": [
        "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1",
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t3\t1",
        "2\t0\t3\t16\t0\t0\t0\t0\t47.397787\t8.545594\t3\t1",
        "3\t0\t3\t16\t0\t0\t0\t0\t47.397787\t8.545660\t3\t1",
        "4\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1",
    ],
    "px4": [
        "0\t1\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t3\t1",
        "1\t0\t3\t16\t0\t0\t0\t0\t47.397787\t8.545594\t3\t1",
        "2\t0\t3\t16\t0\t0\t0\t0\t47.397787\t8.545660\t3\t1",
        "3\t0\t3\t21\t0\t0\t0\t0\t47.397787\t8.545660\t0\t1",
    ],
}
# An inclusion polygon (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4 vertices) around both.
FENCE = [
    f"{i}\t0\t0\t5001\t4\t0\t0\t0\t{lat}\t{lon}\t0\t1"
    for i, (lat, lon) in enumerate(
        [(47.3976, 8.5453), (47.3980, 8.5453), (47.3980, 8.5459), (47.3976, 8.5459)]
    )
]


def run(autopilot: str, out: Path, mavproxy: str) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / "mission.txt").write_text("QGC WPL 110\n" + "\n".join(MISSIONS[autopilot]) + "\n")
    (out / "fence.txt").write_text("QGC WPL 110\n" + "\n".join(FENCE) + "\n")
    lines: queue.Queue[str] = queue.Queue()
    log = open(out / "mavproxy.out", "w")

    def expect(text: str, timeout_s: float = 30.0) -> None:
        w0 = time.monotonic()
        while time.monotonic() - w0 < timeout_s:
            try:
                if text in lines.get(timeout=0.5):
                    return
            except queue.Empty:
                pass
        raise TimeoutError(f"MAVProxy never printed {text!r} within {timeout_s:g} s")

    with SitlProcess(
        DEMO_SCENARIO,
        url="udpin:127.0.0.1:0",
        port_file=out / "sitl.port",
        speed=2.0,
        autopilot=autopilot,
        seed=0,
        truth=out / "truth.jsonl",
        log=out / "sitl.log",
        duration_s=600,
    ) as sitl:
        port = sitl.wait_port(30)
        args = [mavproxy, f"--master=udpout:127.0.0.1:{port}", "--nowait", "--mav20"]
        mp = subprocess.Popen(
            [*args, "--state-basedir", str(out)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=out,
        )

        def reader() -> None:
            for ln in mp.stdout:
                log.write(ln)
                log.flush()
                lines.put(ln)

        threading.Thread(target=reader, daemon=True).start()

        def cmd(text: str) -> None:
            log.write(f">>> {text}\n")
            mp.stdin.write(text + "\n")
            mp.stdin.flush()

        ok = False
        try:
            expect("online system", 60)
            expect("Received", 60)  # its parameter download done
            cmd(f"wp load {out / 'mission.txt'}")
            expect("TYPE_MISSION: ACCEPTED")
            cmd("wp list")
            expect("Saved waypoints")
            # MAVProxy sends no MISSION_ACK after a download: PX4 stays in SENDLIST until its
            # protocol timeout ("Operation timeout") and answers the next upload "Busy".
            if autopilot == "px4":
                expect("Operation timeout")
            cmd(f"fence load {out / 'fence.txt'}")
            expect("TYPE_FENCE: ACCEPTED")
            cmd("fence list")
            expect("Saved fence items")
            if autopilot == "px4":
                expect("Operation timeout")
            cmd("rally list")
            expect("rally items")
            if autopilot == "ardupilot":
                cmd("mode GUIDED")
                expect("GUIDED>")
                cmd("arm throttle")
                expect("ARMED")
                cmd("takeoff 3")
                expect("NAV_TAKEOFF: ACCEPTED")
                cmd("mode AUTO")
                expect("AUTO>")
            else:
                cmd("arm throttle")
                expect("ARMED")
                # MAVProxy 1.8.75's `mode MISSION` fails on PX4 ("required argument is not a
                # float"): the same mode as a raw DO_SET_MODE (custom, AUTO, MISSION).
                cmd("long DO_SET_MODE 1 4 4")
                expect("MISSION>")
            expect("DISARMED", 240)
            ok = True
        except TimeoutError as e:
            print(f"mavproxy_check: {e}", file=sys.stderr)
        finally:
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait()
            sitl.stop()
            log.close()
    _, events, final = read_truth(out / "truth.jsonl")
    reached = [e["seq"] for e in events if e["event"] == "mission_item_reached"]
    finished = any(e["event"] == "mission_finished" for e in events)
    landed = bool(final and final.get("landed")) and not (final or {}).get("armed", True)
    print(f"{autopilot}: steps {'all seen' if ok else 'INCOMPLETE'}; items reached {reached}; "
          f"mission finished {finished}; landed and disarmed {landed}")  # fmt: skip
    return 0 if ok and finished and landed else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("autopilot", choices=("px4", "ardupilot"))
    p.add_argument("out", type=Path)
    p.add_argument("--mavproxy", default="mavproxy.py", help="the mavproxy.py to run")
    a = p.parse_args()
    return run(a.autopilot, a.out, a.mavproxy)


if __name__ == "__main__":
    sys.exit(main())
