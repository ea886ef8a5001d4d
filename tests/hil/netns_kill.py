"""Run inside a loopback-only network namespace (see test_processes.py): the simulator and the
service as two processes on udp_multicast; SIGKILL the service while it drives the thrusters.

    python tests/hil/netns_kill.py OUT_DIR
Writes OUT_DIR/kill_time (host monotonic s) and the simulator's OUT_DIR/truth.csv.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from controller.guidance.mission import dump_mission
from hil_sim.scenario import load_scenario

CAN = "udp_multicast:239.74.163.2"


def main() -> int:
    out = Path(sys.argv[1])
    link = out / "board.pty"
    py = sys.executable
    sim = subprocess.Popen([py, "-m", "hil_sim.cli", "serve", "--scenario", "default", "--can",
                            CAN, "--pty-link", str(link), "--truth", str(out / "truth.csv"),
                            "--duration", "30"])  # fmt: skip
    t0 = time.monotonic()
    while not link.is_symlink():
        if time.monotonic() - t0 > 30 or sim.poll() is not None:
            print("simulator did not start", file=sys.stderr)
            return 1
        time.sleep(0.05)
    mission = out / "mission.toml"
    mission.write_text(dump_mission(load_scenario("default").mission))
    ctl = subprocess.Popen([py, "-m", "controller.cli", "run", "--serial", str(link), "--can", CAN,
                            "--mission", str(mission), "--record", str(out)])  # fmt: skip
    time.sleep(12.0)  # armed at 3 s, diving by now
    kill_t = time.monotonic()
    ctl.send_signal(signal.SIGKILL)
    ctl.wait()
    time.sleep(2.0)
    sim.send_signal(signal.SIGTERM)
    sim.wait(timeout=20)
    (out / "kill_time").write_text(f"{kill_t:.6f}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
